"""The fast paths of the patch core equal their plain definitions."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from skrbf._core._kernel import polynomial_matrix, polynomial_powers
from skrbf._core._linalg import nullspace, project_blocks
from skrbf._core._patches import kd_cells, patch_kernels, patch_spectra, stacked_kernel


@pytest.mark.parametrize("d", [1, 2, 3])
def test_patch_kernels_equal_the_stacked_kernel(d):
    Xl = np.random.default_rng(0).uniform(-1, 1, size=(5, 17, d))
    K = patch_kernels(Xl)
    ref = stacked_kernel(Xl, Xl)
    assert_allclose(K, ref, rtol=1e-14, atol=1e-296)
    assert_array_equal(K, np.swapaxes(K, 1, 2))
    assert_array_equal(K[:, np.arange(17), np.arange(17)], 0.0)


@pytest.mark.parametrize("degree", [1, 2])
def test_patch_spectra_are_the_projected_eigenvalues(degree):
    Xl = np.random.default_rng(1).uniform(-1, 1, size=(4, 30, 2))
    ns = nullspace(polynomial_matrix(Xl, polynomial_powers(2, degree)))
    G = project_blocks(ns, stacked_kernel(Xl, Xl))[0]
    ref = np.linalg.eigh(G)[0]
    ev = patch_spectra(Xl, degree)
    assert_allclose(ev, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())


def _kd_cells_lexsort(X, cap):
    """The definition (one stable lexsort per level), for comparison."""
    from math import ceil

    N = X.shape[0]
    order = np.arange(N)
    starts, sizes = np.array([0]), np.array([N])
    leaves = np.array([max(1, ceil(N / cap))])
    while np.any(leaves > 1):
        split = leaves > 1
        Xo = X[order]
        width = np.maximum.reduceat(Xo, starts, axis=0) - np.minimum.reduceat(Xo, starts, axis=0)
        axis = np.argmax(width, axis=1)
        seg = np.repeat(np.arange(starts.size), sizes)
        key = np.where(split[seg], Xo[np.arange(N), axis[seg]], 0.0)
        order = order[np.lexsort((key, seg))]
        low_leaves = leaves // 2
        low = np.where(split, np.rint(sizes * low_leaves / leaves).astype(int), sizes)
        starts = np.stack([starts, starts + low], axis=1).reshape(-1)
        sizes = np.stack([low, sizes - low], axis=1).reshape(-1)
        leaves = np.stack(
            [np.where(split, low_leaves, leaves), np.where(split, leaves - low_leaves, 0)], axis=1
        ).reshape(-1)
        keep = leaves > 0
        starts, sizes, leaves = starts[keep], sizes[keep], leaves[keep]
    return np.split(order, starts[1:])


@pytest.mark.parametrize(
    "make",
    [
        lambda rng: rng.uniform(size=(3000, 2)),
        lambda rng: rng.normal(size=(1001, 3)),
        lambda rng: rng.normal(size=(500, 1)),
        # a grid: many equal coordinates
        lambda rng: np.column_stack([np.repeat(np.arange(40.0), 25), np.tile(np.arange(25.0), 40)]),
    ],
)
@pytest.mark.parametrize("cap", [7, 34, 82])
def test_kd_cells_equal_their_definition(make, cap):
    X = make(np.random.default_rng(2))
    cells = kd_cells(X, cap)
    ref = _kd_cells_lexsort(X, cap)
    assert len(cells) == len(ref) == -(-X.shape[0] // cap)
    for a, b in zip(cells, ref, strict=True):
        assert_array_equal(np.sort(a), np.sort(b))
    assert max(c.size for c in cells) <= cap
    assert_array_equal(np.sort(np.concatenate(cells)), np.arange(X.shape[0]))


def test_patch_kernels_public_fallback(monkeypatch):
    from skrbf._core import _patches

    Xl = np.random.default_rng(3).uniform(-1, 1, size=(3, 12, 2))
    fast = patch_kernels(Xl)
    monkeypatch.setattr(_patches, "_pdist_sq", None)
    assert_array_equal(patch_kernels(Xl), fast)


def _patch_queries(seed, P, n, t, E, n_used):
    """Random degree-1 patch splines in 2-D and ``E`` pairs on the first ``n_used`` patches."""
    from skrbf._core._patches import local_frames

    rng = np.random.default_rng(seed)
    Xm = rng.uniform(size=(P, n, 2))
    frames = local_frames(Xm)
    Xl = (Xm - frames.shift[:, None, :]) / frames.scale[:, None, None]
    coef, poly = rng.standard_normal((P, n, t)), rng.standard_normal((P, 3, t))
    patch = rng.integers(0, n_used, size=E)
    Xq = rng.uniform(size=(E, 2))
    return Xl, frames, coef, poly, patch, Xq


@pytest.mark.parametrize("t", [1, 2])
def test_evaluate_patches_by_patch_equals_by_pair(monkeypatch, t):
    from skrbf._core import _patches
    from skrbf._core._patches import evaluate_patches

    P, n = 6, 15
    # the last patch has no pair
    Xl, frames, coef, poly, patch, Xq = _patch_queries(4, P, n, t, 400, P - 1)
    monkeypatch.setattr(_patches, "BY_PATCH_PAIRS", 10**9)
    by_pair = evaluate_patches(Xl, coef, poly, 1, frames, patch, Xq, chunk=7 * n)
    monkeypatch.setattr(_patches, "BY_PATCH_PAIRS", 1)
    by_patch = evaluate_patches(Xl, coef, poly, 1, frames, patch, Xq, chunk=7 * n)
    assert_allclose(by_patch, by_pair, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("by_patch", [False, True])
def test_evaluate_patches_same_bits_on_any_threads(monkeypatch, by_patch):
    """The blocks of evaluate_patches are fixed: one thread or three, the same values."""
    import threadpoolctl

    from skrbf._core import _kernel, _patches
    from skrbf._core._patches import evaluate_patches

    P, n = 9, 15
    Xl, frames, coef, poly, patch, Xq = _patch_queries(5, P, n, 2, 700, P)
    monkeypatch.setattr(_patches, "BY_PATCH_PAIRS", 1 if by_patch else 10**9)
    monkeypatch.setattr(_patches, "BY_PATCH_GROUP", 2)
    calls = []
    real = _kernel.ordered_map

    def spy(work, tasks, n_threads=None, **kw):
        calls.append((len(tasks), n_threads))
        return real(work, tasks, 3, **kw)

    monkeypatch.setattr(_kernel, "ordered_map", spy)
    threaded = evaluate_patches(Xl, coef, poly, 1, frames, patch, Xq, chunk=5 * n)
    assert calls and calls[0][0] > 3  # several blocks, run on three threads
    monkeypatch.setattr(_kernel, "ordered_map", real)
    with threadpoolctl.threadpool_limits(1):
        one = evaluate_patches(Xl, coef, poly, 1, frames, patch, Xq, chunk=5 * n)
    assert_array_equal(threaded, one)


def test_patch_solve_falls_back_to_the_eigen_path(monkeypatch):
    """A system Cholesky rejects is solved by the eigendecomposition (minimum norm)."""
    from types import SimpleNamespace

    from scipy.linalg import lapack

    from skrbf._core import _patches
    from skrbf._core._patches import patch_fits, patch_solve

    rng = np.random.default_rng(6)
    P, n = 20, 18
    Xl = rng.uniform(-1, 1, size=(P, n, 2))
    y = rng.standard_normal((P, n, 1))
    rho = np.full(P, 1e-3)
    calls = []

    def potrf(a, **kw):
        calls.append(1)
        factor, info = lapack.dpotrf(a, **kw)
        return factor, (1 if len(calls) in (3, 18) else info)  # patches 2 and 17 "fail"

    fake = SimpleNamespace(dpotrf=potrf, dpotrs=lapack.dpotrs)
    monkeypatch.setattr(_patches, "lapack", fake)
    coef, poly = patch_solve(Xl, y, None, rho, 1)
    assert len(calls) == P
    monkeypatch.undo()
    ref = patch_fits(Xl, y, None, rho, 1)
    for j in (2, 17):  # exactly the eigen path's solution there
        assert_array_equal(coef[j], patch_fits(Xl[[j]], y[[j]], None, rho[[j]], 1).coef[0])
    assert_allclose(coef, ref.coef, rtol=1e-8, atol=1e-8 * np.abs(ref.coef).max())
    assert_allclose(poly, ref.poly_coef, rtol=1e-8, atol=1e-8 * np.abs(ref.poly_coef).max())
