"""
===========================================================
How sure is the surface? Standard errors, bands, gradients
===========================================================

A thin plate smoothing spline is the posterior mean of a Gaussian process
with a flat prior on its polynomial part (Wahba 1983). Its posterior
standard deviation, ``predict(X, return_std=True)``, says how far to trust
each part of the fitted surface; ``predict_interval`` turns it into bands
for the surface or for a new observation, and ``predict_gradient`` gives the
exact slope. See :ref:`uncertainty`.
"""

import matplotlib.pyplot as plt
import numpy as np

from skrbf import ThinPlateSplineCV
from skrbf.datasets import franke

rng = np.random.default_rng(0)
X = rng.uniform(size=(300, 2))
X = X[(X[:, 0] < 0.55) | (X[:, 1] < 0.55) | (rng.uniform(size=300) < 0.15)]  # a sparse corner
y = franke(X) + 0.05 * rng.normal(size=X.shape[0])
cv = ThinPlateSplineCV(random_state=0).fit(X, y)
sigma = cv.noise_std_  # RSS_w / (N - tr H) at the chosen rho
print(f"{X.shape[0]} points, rho = {cv.rho_:.3g}, noise_std_ = {sigma:.4f} (true 0.05)")

# %%
# The fit and its posterior standard deviation on a grid. The std grows
# away from the data: in the sparsely sampled corner and beyond the edges.

g = np.linspace(0, 1, 60)
gx, gy = np.meshgrid(g, g)
grid = np.column_stack([gx.ravel(), gy.ravel()])
pred, std = cv.predict(grid, return_std=True)

fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), layout="constrained")
im = axes[0].pcolormesh(gx, gy, pred.reshape(gx.shape), shading="auto")
axes[0].set_title("fit")
fig.colorbar(im, ax=axes[0])
im = axes[1].pcolormesh(gx, gy, std.reshape(gx.shape), shading="auto", cmap="magma")
axes[1].plot(X[:, 0], X[:, 1], "w.", ms=2)
axes[1].set_title("posterior std of the fit")
fig.colorbar(im, ax=axes[1])
for ax in axes:
    ax.set_aspect("equal")

# %%
# Bands along the transect y = 0.8, through the sparse corner: the 95%
# credible band for the surface (``kind="confidence"``), the wider band for
# a new observation (``kind="prediction"``, adding the noise variance), and
# the bootstrap percentile band of refits at the chosen rho.

t = np.linspace(0, 1, 200)
line = np.column_stack([t, np.full_like(t, 0.8)])
mean = cv.predict(line)
lo_c, hi_c = cv.predict_interval(line, kind="confidence")
lo_p, hi_p = cv.predict_interval(line, kind="prediction")
lo_b, hi_b = cv.predict_interval(line, kind="bootstrap", n_bootstraps=50, random_state=0)

fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
ax.fill_between(t, lo_p, hi_p, color="C0", alpha=0.15, label="prediction (new observation)")
ax.fill_between(t, lo_c, hi_c, color="C0", alpha=0.35, label="confidence (surface)")
ax.plot(t, lo_b, "C1--", lw=1, label="bootstrap percentile")
ax.plot(t, hi_b, "C1--", lw=1)
ax.plot(t, mean, "C0", label="fit")
ax.plot(t, franke(line), "k:", label="truth")
near = np.abs(X[:, 1] - 0.8) < 0.03
ax.plot(X[near, 0], y[near], "k.", ms=4, label="data within 0.03")
ax.set_xlabel("x (y = 0.8)")
ax.legend(fontsize=8)

# %%
# The exact gradient of the fit (``predict_gradient``; the kernel
# ``r^2 log r`` is continuously differentiable, also at the data points).

c = np.linspace(0.05, 0.95, 16)
cx, cy = np.meshgrid(c, c)
coarse = np.column_stack([cx.ravel(), cy.ravel()])
grad = cv.predict_gradient(coarse)

fig, ax = plt.subplots(figsize=(5.5, 5), layout="constrained")
ax.contour(gx, gy, pred.reshape(gx.shape), levels=15, linewidths=0.7)
ax.quiver(coarse[:, 0], coarse[:, 1], grad[:, 0], grad[:, 1], angles="xy")
ax.set_aspect("equal")
ax.set_title("gradient of the fit")
plt.show()
