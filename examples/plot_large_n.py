"""
====================================================================
100,000 points: a rank-reduced spline with rho chosen by GCV / REML
====================================================================

The exact thin plate spline needs the dense ``N x N`` kernel, which stops
near ``N = 5,000``. With ``n_basis=k`` the spline is fitted in a space of
``k`` basis functions (Wood's eigen-truncated thin plate regression spline
on space-filling centres): the 100,000 points are streamed once into a
``k x k`` factor and one decomposition of it gives GCV and REML for every
rho of the grid. See :ref:`large_n`.
"""

import time

import matplotlib.pyplot as plt
import numpy as np

from skrbf import ThinPlateSplineCV
from skrbf.datasets import franke

rng = np.random.default_rng(0)
X = rng.uniform(size=(100_000, 2))
y = franke(X) + 0.05 * rng.normal(size=X.shape[0])

t0 = time.perf_counter()
cv = ThinPlateSplineCV(n_basis=120, criterion="gcv", random_state=0).fit(X, y)
elapsed = time.perf_counter() - t0
check = cv.best_estimator_.k_check_
print(
    f"N = {X.shape[0]}, n_basis = {cv.n_basis_}: rho = {cv.rho_:.3g} chosen by GCV "
    f"in {elapsed:.2f} s (fit start to fitted model)"
)
print(
    f"k-check: effective dof {check['effective_dof']:.1f} of {check['n_basis']}, "
    f"k-index {check['k_index']:.2f} (p = {check['p_value']:.2f}), "
    f"adequate: {check['adequate']}"
)

# %%
# Both criteria along the whole grid, from the same decomposition. REML is
# the negative restricted log-likelihood (``cv_results_["reml"]``; infinite
# at ``rho = 0``, where the rank-reduced fit is unpenalised least squares
# with residual degrees of freedom left).

res = cv.cv_results_
pos = cv.rhos_ > 0
fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
ax.semilogx(cv.rhos_[pos], res["gcv"][pos], "o-", label="GCV")
ax.set_xlabel("rho")
ax.set_ylabel("GCV")
ax2 = ax.twinx()
ax2.semilogx(cv.rhos_[pos], res["reml"][pos], "s-", color="C1", label="REML")
ax2.set_ylabel("REML (-log restricted likelihood)")
j_reml = int(np.nanargmin(np.where(pos, res["reml"], np.nan)))
ax.axvline(cv.rho_, color="C0", ls=":")
ax2.axvline(cv.rhos_[j_reml], color="C1", ls="--")
fig.legend(loc="upper center", ncols=2)

# %%
# The fitted surface and its error against the truth on a 100 x 100 grid.

g = np.linspace(0, 1, 100)
gx, gy = np.meshgrid(g, g)
grid = np.column_stack([gx.ravel(), gy.ravel()])
pred = cv.predict(grid)
err = pred - franke(grid)
print(f"true RMSE on the grid: {np.sqrt(np.mean(err**2)):.5f}")

fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), layout="constrained")
im = axes[0].pcolormesh(gx, gy, pred.reshape(gx.shape), shading="auto")
axes[0].set_title(f"fit from {X.shape[0]} noisy points")
fig.colorbar(im, ax=axes[0])
im = axes[1].pcolormesh(gx, gy, err.reshape(gx.shape), shading="auto", cmap="RdBu_r")
axes[1].set_title("fit - truth")
fig.colorbar(im, ax=axes[1])
plt.show()

# %%
# Binned data (``discretize``, as mgcv's ``bam(discrete=TRUE)``): the points
# are rounded onto a grid of square cells, each replaced by its cell's
# weighted centroid, and the design is evaluated once per occupied cell
# (``"auto"``: ``ceil(12 sqrt(n_basis))`` bins along the widest axis). The fit
# is the rank-reduced fit of the replaced points, from per-cell sums.

t0 = time.perf_counter()
binned = ThinPlateSplineCV(n_basis=120, criterion="gcv", discretize="auto", random_state=0).fit(
    X, y
)
elapsed_binned = time.perf_counter() - t0
err_binned = binned.predict(grid) - franke(grid)
print(
    f"discretize='auto': {binned.n_cells_} cells, rho = {binned.rho_:.3g} in "
    f"{elapsed_binned:.2f} s, true RMSE {np.sqrt(np.mean(err_binned**2)):.5f}"
)
