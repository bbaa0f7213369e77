"""
Fine detail at large N: the partition-of-unity spline
=====================================================

A surface with many narrow bumps, sampled at 6,000 scattered points with
noise. :class:`~skrbf.PartitionOfUnityTPSCV` covers the data with
overlapping patches, fits an exact thin plate spline on each, blends them
with smooth weights and chooses the patch size and rho by the exact
leave-one-out error of the *blended* surface (``patch_size="auto"``: 100
points, then larger patches while a patch carries few effective degrees of
freedom and the criterion improves beyond its noise; ``rho_selection="auto"``:
one rho for the data, or each patch its own where that wins a cross-fitted
leave-one-out comparison, as here, where the bumps' widths vary). The
figure shows the truth, the fit,
the patches' centres and supports, and the criterion along the rho path of
every patch size tried.
"""

import time

import matplotlib.pyplot as plt
import numpy as np

from skrbf import PartitionOfUnityTPSCV

rng = np.random.default_rng(0)
centres = rng.uniform(size=(120, 2))
widths = rng.uniform(0.02, 0.05, 120)
heights = rng.standard_normal(120)


def surface(X):
    d2 = ((X[:, None, :] - centres[None]) ** 2).sum(-1)
    return np.exp(-d2 / (2 * widths**2)) @ heights


X = rng.uniform(size=(6_000, 2))
y = surface(X) + 0.05 * rng.standard_normal(X.shape[0])

t0 = time.perf_counter()
cv = PartitionOfUnityTPSCV().fit(X, y)
seconds = time.perf_counter() - t0

g = np.linspace(0, 1, 120)
G = np.column_stack([a.ravel() for a in np.meshgrid(g, g)])
truth = surface(G)
fit = cv.predict(G)
rmse = np.sqrt(np.mean((fit - truth) ** 2))
print(f"{cv.n_patches_} patches of {cv.patch_size_} points, rho chosen {cv.rho_selection_}")
print(f"rho = {cv.rho_:.3g} (per patch: the median of cv.patch_rhos_)")
print(f"fit in {seconds:.1f} s; RMSE against the truth on a 120 x 120 grid: {rmse:.4f}")

# %%
# The truth, the blended fit and the patches
# ------------------------------------------
fig, axes = plt.subplots(1, 3, figsize=(12, 4), layout="constrained")
kw = {"extent": (0, 1, 0, 1), "origin": "lower", "vmin": truth.min(), "vmax": truth.max()}
axes[0].imshow(truth.reshape(120, 120), **kw)
axes[0].set_title("truth")
axes[1].imshow(fit.reshape(120, 120), **kw)
axes[1].set_title(f"blended fit (RMSE {rmse:.3f})")
axes[2].scatter(*cv.patch_centers_.T, s=2, color="k")
for c, r in zip(cv.patch_centers_[::15], cv.patch_radii_[::15], strict=True):
    axes[2].add_patch(plt.Circle(c, r, fill=False, lw=0.6, color="tab:blue"))
axes[2].set(xlim=(0, 1), ylim=(0, 1), aspect="equal", title="centres (every 15th support)")
for ax in axes:
    ax.set_xticks([])
    ax.set_yticks([])

# %%
# The blended leave-one-out error along the rho path
# --------------------------------------------------
# One eigendecomposition per patch gives the whole path; the error is that
# of the blended surface with one rho for every patch, exact for it (no
# refits). The dashed line is the chosen rho (with per-patch rhos, their
# median).
res = cv.cv_results_
rhos = np.array(res["param_rho"], dtype=float)
sizes = np.array(res["param_patch_size"], dtype=int)
fig, ax = plt.subplots(figsize=(5, 3.5), layout="constrained")
for size in np.unique(sizes):
    on = (sizes == size) & (rhos > 0)
    ax.semilogx(rhos[on], res["loo_error"][on], "o-", ms=3, label=f"blended LOO, {size} points")
on = (sizes == cv.patch_size_) & (rhos > 0)
ax.semilogx(rhos[on], res["training_error"][on], "s-", ms=3, label="training (chosen size)")
ax.axvline(cv.rho_, color="k", lw=0.8, ls="--")
ax.set(xlabel="rho", ylabel="mean squared error")
ax.legend()
plt.show()
