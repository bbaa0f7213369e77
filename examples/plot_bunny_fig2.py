"""
=========================================================
The paper's Fig. 2 on the bunny: error curves against rho
=========================================================

Liew, Ramli & Majid (2016) pick 200 points of the Stanford bunny at random,
fit a thin plate spline to the 50 nearest of them around each point, and plot
the training error (Eq. 6) and the bootstrap leave-one-out error (Eq. 7),
averaged over the neighbourhoods, against rho for several noise levels
(their Fig. 2). Without noise the best rho is close to zero; with noise,
Eq. 7 has a minimum at a positive rho that grows with the noise, while the
training error only grows with rho.

This is a small configuration of the same study, so that it runs in
seconds: 200 random points, neighbourhoods of ``k = 20`` around 60 of them,
``B = 20`` bootstrap sets, noise levels 0, 0.5 and 1 in units of the mean
nearest-neighbour distance ``h`` of the 200 points
(:func:`skrbf.datasets.add_noise`). Each neighbourhood's heights are taken
over its least-squares plane (a PCA frame, as in
:class:`~skrbf.surface.LocalTPSSmoother`), where the paper takes
``z = f(x, y)`` in the scan's coordinates, and rho is given in units of
``h**2`` (it has the units of a squared length). ``loss="absolute"`` and
``scale_rho_by_size=False`` keep the paper's Eq. 7 exactly. See :ref:`surface`.
"""

import warnings

import matplotlib.pyplot as plt
import numpy as np
from scipy.spatial import cKDTree

from skrbf import ThinPlateSplineCV
from skrbf.datasets import add_noise, load_bunny, mean_nn_distance
from skrbf.model_selection import BootstrapLOOSplitter

rng = np.random.default_rng(0)
vertices = load_bunny().vertices
cloud = vertices[rng.choice(vertices.shape[0], 200, replace=False)]
h = mean_nn_distance(cloud)
centres = rng.choice(cloud.shape[0], 60, replace=False)
rhos = np.concatenate([[0.0], np.geomspace(1e-3, 1e3, 13)]) * h**2
print(f"h = {h:.4g}; rho / h^2 from 0 to {rhos[-1] / h**2:g}")


def local_heights(points):
    """Heights over the least-squares plane: (u, v) and w in a PCA frame."""
    centred = points - points.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    local = centred @ axes.T
    return local[:, :2], local[:, 2]


def study(level):
    """Training error and Eq. 7, averaged over the neighbourhoods."""
    noisy = add_noise(cloud, level, random_state=1) if level else cloud
    _, neighbours = cKDTree(noisy).query(noisy[centres], k=20)
    train, boot = [], []
    for i, idx in enumerate(neighbours):
        uv, w = local_heights(noisy[idx])
        cv = ThinPlateSplineCV(
            rhos,
            cv=BootstrapLOOSplitter(20, random_state=i),
            loss="absolute",
            scale_rho_by_size=False,
            refit=False,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # rho = 0 on close points; never-out-of-bag points
            cv.fit(uv, w)
        train.append(cv.cv_results_["training_error"])
        boot.append(cv.cv_results_["bootstrap_loo_error"])
    return np.mean(train, axis=0), np.mean(boot, axis=0)


levels = (0.0, 0.5, 1.0)
results = {level: study(level) for level in levels}

# %%
# One panel per noise level, errors in units of ``h``; the minimum of Eq. 7 is
# marked. rho = 0 (interpolation) is off the log axis: its values are printed.

fig, axes = plt.subplots(1, 3, figsize=(11, 3.6), sharey=True)
x = rhos[1:] / h**2
for ax, level in zip(axes, levels, strict=True):
    train, boot = results[level]
    ax.plot(x, train[1:] / h, "-", color="tab:gray", label="training error (Eq. 6)")
    ax.plot(x, boot[1:] / h, "-", color="tab:blue", label="bootstrap LOO (Eq. 7)")
    j = int(np.argmin(boot))
    ax.plot(rhos[j] / h**2, boot[j] / h, "o", color="tab:blue", ms=8, mfc="none", mew=2)
    ax.set_xscale("log")
    ax.set_xlabel(r"$\rho / h^2$")
    ax.set_title(f"noise {level:g} h")
    print(
        f"noise {level:g} h: at rho = 0 training {train[0] / h:.3f} h, Eq. 7 {boot[0] / h:.3f} h; "
        f"Eq. 7 is smallest at rho = {rhos[j] / h**2:g} h^2 ({boot[j] / h:.3f} h)"
    )
axes[0].set_ylabel("mean absolute error / h")
axes[0].legend(fontsize=8, loc="upper left")
fig.suptitle("Bunny, 60 neighbourhoods of 20 points among 200, B = 20")
fig.tight_layout()
