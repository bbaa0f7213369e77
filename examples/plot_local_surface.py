"""
===========================================================
One local surface of the bunny: interpolation vs chosen rho
===========================================================

The paper's Figs. 3-10 show, for a neighborhood of 50 bunny points, the
thin plate spline surface at several values of rho: at rho = 0 it passes
through every noisy point and wrinkles; at the rho chosen by the bootstrap
leave-one-out error it follows the shape and ignores the noise.

Here :class:`~skrbf.surface.LocalTPSSmoother` chooses rho (and the polynomial
degree) for a noisy subset of the bunny, and
:meth:`~skrbf.surface.LocalTPSSmoother.local_surface` evaluates one
neighborhood's height field, in its local frame (coordinates divided by the
neighborhood's radius). A second smoother with ``rhos=[0.0]`` and the same
neighborhoods and frames gives the interpolating surface. See :ref:`surface`.
"""

import matplotlib.pyplot as plt
import numpy as np

from skrbf.datasets import add_noise, load_bunny
from skrbf.surface import LocalTPSSmoother

rng = np.random.default_rng(0)
vertices = load_bunny().vertices
points = add_noise(
    vertices[rng.choice(vertices.shape[0], 2000, replace=False)], 1.0, random_state=0
)

params = dict(
    n_neighbors=50,
    criterion="bootstrap_loo",  # the paper's Eq. 7 (the smoother's default is exact LOO)
    n_bootstraps=20,
    n_select=200,
    n_passes=1,
    random_state=0,
)
chosen = LocalTPSSmoother(**params).fit(points)
# One candidate, rho = 0: nothing to choose, so no bootstrap fits are needed.
only_zero = dict(params, rhos=[0.0], degree=int(chosen.degree_[0]), criterion="loo")
interp = LocalTPSSmoother(**only_zero).fit(points)
# pooled selection: one (degree, rho) for every point
print(f"chosen: degree {chosen.degree_[0]}, rho {chosen.rho_[0]:g} (units of the squared radius)")

# %%
# The neighborhood of point 13 (the paper shows points 13 and 213 of its
# sample), at rho = 0 and at the chosen rho, with its 50 points.

index = 13
models = [
    (interp, r"$\rho = 0$: interpolation"),
    (chosen, rf"chosen $\rho = {chosen.rho_[0]:.3g}$"),
]
surfaces = [model.local_surface(index, grid_size=30) for model, _ in models]
heights = np.concatenate([np.ravel(s["local_grid"][..., 2]) for s in surfaces])
heights = np.concatenate([heights, surfaces[0]["local_points"][:, 2]])
zlim = (heights.min(), heights.max())

fig = plt.figure(figsize=(10, 4.6))
for k, ((_, title), surf) in enumerate(zip(models, surfaces, strict=True)):
    G, L = surf["local_grid"], surf["local_points"]
    ax = fig.add_subplot(1, 2, k + 1, projection="3d")
    ax.plot_surface(G[..., 0], G[..., 1], G[..., 2], cmap="viridis", alpha=0.75, linewidth=0)
    ax.scatter(L[:, 0], L[:, 1], L[:, 2], color="tab:green", s=12, depthshade=False)
    ax.set_zlim(*zlim)
    ax.set_title(title)
    ax.set_xlabel("u")
    ax.set_ylabel("v")
    ax.set_zlabel("w")
    ax.view_init(elev=20, azim=-60)
    span = np.ptp(G[..., 2])
    print(f"{title:<28} height range of the surface {span:.3f} (radius units)")
fig.suptitle("Bunny (2,000 points, noise 1 h): one neighborhood of 50 points, same scale")
fig.tight_layout()
