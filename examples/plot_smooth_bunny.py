"""
=========================================
Smoothing the noisy bunny, point by point
=========================================

5,000 vertices of the Stanford bunny with Gaussian noise of one mean
nearest-neighbor distance ``h`` per coordinate
(:func:`skrbf.datasets.add_noise`), smoothed by
:class:`~skrbf.surface.LocalTPSSmoother`: every point is moved onto a local
thin plate spline fitted to its neighborhood, with one rho and degree for
the cloud chosen by exact leave-one-out cross-validation (the smoother's
default; ``criterion="bootstrap_loo"`` uses the paper's Eq. 7 instead). Each point is coloured
by its distance to the clean surface, the bunny's triangle mesh
(:func:`skrbf.surface.distance_to_mesh`). See :ref:`surface`.
"""

import time

import matplotlib.pyplot as plt
import numpy as np

from skrbf.datasets import add_noise, load_bunny, mean_nn_distance
from skrbf.surface import LocalTPSSmoother, distance_to_mesh

bunny = load_bunny()
rng = np.random.default_rng(0)
clean = bunny.vertices[np.sort(rng.choice(bunny.vertices.shape[0], 5000, replace=False))]
h = mean_nn_distance(clean)
noisy = add_noise(clean, 1.0, random_state=0)

t0 = time.perf_counter()
smoother = LocalTPSSmoother(n_neighbors=30, n_bootstraps=20, n_select=300, random_state=0)
smoothed = smoother.fit_transform(noisy)
elapsed = time.perf_counter() - t0

before = distance_to_mesh(noisy, bunny.vertices, bunny.faces)
after = distance_to_mesh(smoothed, bunny.vertices, bunny.faces)
print(f"h = {h:.4g}; smoothing took {elapsed:.1f} s ({smoother.n_passes_} pass(es))")
print(
    f"chosen degree {smoother.degree_[0]}, rho {smoother.rho_[0]:g} (units of the squared radius)"
)
print(
    f"distance to the clean surface: mean {before.mean() / h:.3f} h before, "
    f"{after.mean() / h:.3f} h after; 95th percentile {np.quantile(before, 0.95) / h:.3f} h "
    f"before, {np.quantile(after, 0.95) / h:.3f} h after"
)

# %%
# Before and after, on the same colour scale (the bunny's y axis is up).

vmax = np.quantile(before, 0.98) / h
fig = plt.figure(figsize=(10, 5))
for k, (pts, dist, title) in enumerate(
    [(noisy, before, "noisy (noise 1 h)"), (smoothed, after, "smoothed")]
):
    ax = fig.add_subplot(1, 2, k + 1, projection="3d")
    sc = ax.scatter(
        pts[:, 0], pts[:, 2], pts[:, 1], c=dist / h, s=2, cmap="magma_r", vmin=0, vmax=vmax
    )
    ax.set_title(f"{title}: mean distance {dist.mean() / h:.2f} h")
    ax.view_init(elev=10, azim=-70)
    ax.set_box_aspect(np.ptp(pts[:, [0, 2, 1]], axis=0), zoom=1.5)
    ax.set_axis_off()
fig.colorbar(sc, ax=fig.axes, shrink=0.7, label="distance to the clean surface / h")
