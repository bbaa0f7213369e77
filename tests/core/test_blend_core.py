"""The partition-of-unity blending core against direct computations."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from skrbf import ThinPlateSplineRegressor
from skrbf._core import _blend as B
from skrbf._core._kernel import polynomial_matrix, polynomial_powers, tps_kernel
from skrbf._core._path import decompose, path_fit_criteria, path_hat_diag
from skrbf._core._rho_cv import RhoPath


@pytest.mark.parametrize("kind", B.WEIGHT_FUNCTIONS)
def test_patch_weight_shape_and_support(kind):
    q = np.linspace(0.0, 1.5, 301)
    w = B.patch_weight(q * q, kind)
    assert w[0] == 1.0
    assert np.all(np.diff(w) <= 0)  # decreasing in q
    assert np.all(w[q >= 1] == 0.0)
    assert np.all(w[q < 1] > 0.0)
    # The first derivative vanishes at the rim: w ~ o(1 - q) there.
    h = 1e-4
    assert B.patch_weight((1 - h) ** 2, kind) < 10 * h * h
    assert B.patch_weight(np.float64(-0.0), kind) == 1.0


def test_patch_weight_formulas():
    q = np.array([0.0, 0.3, 0.7, 0.99])
    assert_allclose(B.patch_weight(q**2, "quartic"), (1 - q**2) ** 2, rtol=1e-15)
    assert_allclose(B.patch_weight(q**2, "wendland"), (1 - q) ** 4 * (4 * q + 1), rtol=1e-14)
    with pytest.raises(ValueError, match="kind must be one of"):
        B.patch_weight(q, "gauss")


def test_member_weights_radii_and_farthest():
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(4, 7, 2))
    c = pts[:, 0, :]
    d2 = ((pts - c[:, None]) ** 2).sum(-1)
    w = B.member_weights(pts, c)
    assert_allclose(w, (1 - d2 / d2.max(1, keepdims=True)) ** 2)
    assert np.all(w.min(axis=1) == 0.0)  # the farthest member
    r = np.full(4, 2.0)
    assert_allclose(B.member_weights(pts, c, r, "wendland"), B.patch_weight(d2 / 4.0, "wendland"))


def _random_patches(n_points, n_patches, size, seed=0):
    rng = np.random.default_rng(seed)
    rows = np.stack([rng.choice(n_points, size, replace=False) for _ in range(n_patches)])
    w = rng.uniform(0.0, 1.0, rows.shape)
    return rows, w


def test_normalized_weights_are_a_partition_of_unity():
    rows, w = _random_patches(30, 12, 8)
    W, total = B.normalize_weights(rows, w, 30)
    covered = total > 0
    sums = np.bincount(rows.ravel(), W.ravel(), minlength=30)
    assert_allclose(sums[covered], 1.0, rtol=1e-14)
    assert np.all(sums[~covered] == 0.0)
    dense_total = np.zeros(30)
    for r, v in zip(rows.ravel(), w.ravel(), strict=True):
        dense_total[r] += v
    assert_allclose(total, dense_total, rtol=1e-14)


def test_blend_equals_dense_sum_and_chunking():
    n = 25
    rows, w = _random_patches(n, 15, 9, seed=1)
    # One more patch holding every point, so that every point is covered.
    rows = np.concatenate([rows.ravel(), np.arange(n)])
    w = np.concatenate([w.ravel(), np.full(n, 0.05)])
    rng = np.random.default_rng(2)
    values = rng.standard_normal(rows.shape + (4, 2))
    W, total = B.normalize_weights(rows, w, n)
    assert np.all(total > 0)
    dense = np.zeros((n, 4, 2))
    for e in range(rows.size):
        dense[rows[e]] += W[e] * values[e]
    acc = B.BlendAccumulator(n, (4, 2))
    for start in range(0, rows.size, 37):  # chunks of entries
        sl = slice(start, start + 37)
        acc.add(rows[sl], W[sl], values[sl])
    assert_allclose(acc.out, dense, rtol=1e-13, atol=1e-15)
    # The same chunks' partial sums computed on threads, added in chunk
    # order: the bits of add().
    from concurrent.futures import ThreadPoolExecutor

    starts = list(range(0, rows.size, 37))
    with ThreadPoolExecutor(3) as pool:
        parts = list(
            pool.map(
                lambda a: B.BlendAccumulator.partial(
                    rows[a : a + 37], W[a : a + 37], values[a : a + 37]
                ),
                starts,
            )
        )
    split = B.BlendAccumulator(n, (4, 2))
    for part in parts:
        split.add_partial(part)
    split.add_partial(B.BlendAccumulator.partial(rows[:0], W[:0], values[:0]))  # empty: None
    np.testing.assert_array_equal(split.out, acc.out)
    assert B.BlendAccumulator.partial(rows[:0], W[:0], values[:0]) is None
    assert_allclose(B.blend(rows, w, values, n), dense, rtol=1e-13, atol=1e-15)
    # Constant values blend to the constant.
    assert_allclose(B.blend(rows, w, np.full(rows.shape, 3.5), n), 3.5, rtol=1e-14)


def test_blend_rejects_uncovered_points():
    rows = np.array([0, 1, 2])
    with pytest.raises(ValueError, match="1 points lie outside every patch"):
        B.blend(rows, np.array([1.0, 0.0, 1.0]), np.ones(3), 3)
    with pytest.raises(ValueError, match="2 points lie outside"):
        B.blend(rows, np.array([1.0, 1.0, 1.0]), np.ones(3), 5)


def _patch_path(X, y, idx, rhos):
    """Fitted values, exact LOO, hat diagonal of one exact patch spline (raw coordinates)."""
    Xp = X[idx]
    P = polynomial_matrix(Xp, polynomial_powers(X.shape[1], 1))
    sp = decompose(tps_kernel(Xp), P, y[idx])
    pf = path_fit_criteria(sp, y[idx], rhos)
    hdiag = 1.0 - rhos[None, :] * path_hat_diag(sp, rhos)
    return pf.fitted, pf.loo, hdiag


def _two_patches(n=40, seed=3):
    rng = np.random.default_rng(seed)
    X = np.sort(rng.uniform(0, 1, n))[:, None]
    X = np.column_stack([X[:, 0], rng.uniform(0, 0.2, n)])
    y = np.sin(6 * X[:, :1]) + 0.05 * rng.standard_normal((n, 1))
    centers = np.array([[0.3, 0.1], [0.7, 0.1]])
    radii = np.array([0.45, 0.45])
    members = [
        np.flatnonzero(((X - c) ** 2).sum(1) < r * r) for c, r in zip(centers, radii, strict=True)
    ]
    return X, y, centers, radii, members


def test_blended_loo_and_trace_equal_naive_refits():
    X, y, centers, radii, members = _two_patches()
    n = X.shape[0]
    rhos = np.array([1e-4, 1e-3, 1e-2])
    rows = np.concatenate(members)
    w = np.concatenate(
        [B.member_weights(X[m], c, r) for m, c, r in zip(members, centers, radii, strict=True)]
    )
    W, total = B.normalize_weights(rows, w, n)
    assert np.all(total > 0)
    parts = [_patch_path(X, y, m, rhos) for m in members]
    fitted = B.blend(rows, W, np.concatenate([p[0] for p in parts]), n, normalized=True)
    loo = B.blend(rows, W, np.concatenate([p[1] for p in parts]), n, normalized=True)
    hdiag = B.blend(rows, W, np.concatenate([p[2] for p in parts]), n, normalized=True)
    offs = np.cumsum([0] + [m.size for m in members])
    for r, rho in enumerate(rhos):
        # The blended smoother refitted by its definition: each patch an exact
        # spline of its members, blended with the same weights.
        # ``base``: per-patch predictions reused by the patches that do not
        # hold ``changed`` (the left-out point, or the nonzero of a unit vector,
        # whose spline is zero on the patches that do not hold it).
        def smoother(yy, leave_out=None, rho=rho, base=None, changed=None):
            out = np.zeros(n)
            preds = []
            for p, m in enumerate(members):
                if base is not None and changed not in m:
                    pred = base[p]
                else:
                    keep = m if leave_out is None else m[m != leave_out]
                    est = ThinPlateSplineRegressor(rho=rho).fit(X[keep], yy[keep])
                    pred = est.predict(X[m])
                preds.append(pred)
                out[m] += W[offs[p] : offs[p + 1]] * pred
            return out, preds

        fit, base = smoother(y[:, 0])
        assert_allclose(fitted[:, r, 0], fit, rtol=1e-8, atol=1e-10)
        naive_loo = np.array(
            [smoother(y[:, 0], leave_out=i, base=base, changed=i)[0][i] for i in range(n)]
        )
        assert_allclose(loo[:, r, 0], naive_loo, rtol=1e-7, atol=1e-9)
        # The hat matrix: each patch fitted once to its members' unit vectors (one
        # multi-output fit, each column on its own; zero data elsewhere: zero).
        H = np.zeros((n, n))
        for p, m in enumerate(members):
            est = ThinPlateSplineRegressor(rho=rho).fit(X[m], np.eye(m.size))
            H[np.ix_(m, m)] += W[offs[p] : offs[p + 1], None] * est.predict(X[m])
        # against refitting every patch to the first point's unit vector
        assert_allclose(H[:, 0], smoother(np.eye(n)[0])[0], atol=1e-14)
        assert_allclose(hdiag[:, r], np.diag(H), rtol=1e-7, atol=1e-9)
        crit = B.blended_criteria(
            y, np.ones(n), fitted[:, r : r + 1], loo[:, r : r + 1], [hdiag[:, r].sum()], [rho]
        )
        assert_allclose(crit["loo_error"], np.abs(y[:, 0] - naive_loo).mean(), rtol=1e-7)
        resid = y[:, 0] - H @ y[:, 0]
        assert_allclose(crit["gcv"], n * (resid @ resid) / (n - np.trace(H)) ** 2, rtol=1e-7)


def test_one_patch_criteria_equal_the_exact_path():
    rng = np.random.default_rng(5)
    X = rng.uniform(size=(30, 2))
    y = np.column_stack([np.cos(3 * X[:, 0]), X[:, 1] ** 2]) + 0.05 * rng.standard_normal((30, 2))
    path = RhoPath(X, y, np.ones(30), 1)
    rhos = np.array([0.0, 1e-4, 1e-2, 1.0])
    res = path.evaluate(rhos, loss="squared")
    rows = np.arange(30)
    w = B.member_weights(X[None], X.mean(0)[None], np.array([10.0]))[0]
    rho_n = path.to_normalized_units(rhos)
    fit = path.full_fit(rho_n)
    hdiag = 1.0 - rho_n[None, :] * path_hat_diag(path.spectral, rho_n)
    fitted = B.blend(rows, w, fit.fitted, 30)
    loo = B.blend(rows, w, fit.loo, 30)
    dof = B.blend(rows, w, hdiag, 30).sum(axis=0)
    crit = B.blended_criteria(y, np.ones(30), fitted, loo, dof, rhos, "squared")
    for col, v in crit.items():
        assert_allclose(v, res.errors[col], rtol=1e-10, atol=1e-14, equal_nan=True)
    assert_allclose(dof, res.effective_dof, rtol=1e-10)
