"""The rank-reduced engine against the exact spline and naive refits.

Points lie in [-1, 1]^d, so a rho given to the engine and to the regressor
means the same (the regressor's normalisation is exactly equivariant).
"""

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

from skrbf import ThinPlateSplineRegressor
from skrbf._core import _lowrank as lr
from skrbf._core._bootstrap import draw_bootstrap
from skrbf._core._fit import unique_rows
from skrbf._core._kernel import evaluate_tps, polynomial_powers
from skrbf.exceptions import ConditioningWarning

RHOS = np.array([0.0, 1e-4, 1e-2, 1.0, 100.0])


def points(n, d=2, seed=0, t=2):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(n, d))
    y = np.column_stack([np.sin(2.0 * X.sum(axis=1)), np.cos(3.0 * X[:, 0]) * X[:, -1]])[:, :t]
    return X, y + 0.05 * rng.normal(size=y.shape)


def assert_rel(actual, expected, rtol, err_msg=""):
    """Agreement relative to the largest entry of ``expected``."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale, err_msg=err_msg)


def engine(X, y, w, centers, degree, rhos, n_basis=None, **kw):
    powers = polynomial_powers(X.shape[1], degree)
    basis = lr.make_basis(centers, powers, n_basis)
    src = lr.RowSource(basis, X, y, w, **kw)
    pc = lr.pencil(lr.accumulate(src), basis)
    return basis, src, pc, lr.path(pc, rhos)


def predict(basis, theta, Xq):
    lam, a = lr.spline_coefficients(basis, theta)
    return evaluate_tps(Xq, basis.centers, lam, a, basis.powers)


def naive_fit(Z, w, y, S, rho):
    """``(Z^T W Z + rho S) theta = Z^T W y`` solved directly."""
    A = Z.T @ (w[:, None] * Z) + rho * S
    return np.linalg.solve(A, Z.T @ (w[:, None] * y))


def penalty(basis):
    return np.diag(np.concatenate([basis.penalty, np.zeros(basis.powers.shape[0])]))


# --------------------------------------------------------------------------
# Centres = all distinct points: the exact spline
# --------------------------------------------------------------------------
@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("weighted", [False, True])
def test_all_points_is_the_exact_spline(degree, weighted):
    X, y = points(60, seed=degree)
    w = np.random.default_rng(5).uniform(0.5, 2.0, 60) if weighted else np.ones(60)
    Xq = np.random.default_rng(7).uniform(-1.0, 1.0, size=(40, 2))
    basis, src, pc, pf = engine(X, y, w, X, degree, RHOS)
    fitted, _ = lr.row_path(src, pc, pf)
    for j, rho in enumerate(RHOS):
        ref = ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y, sample_weight=w)
        assert ref.condition_rcond_ >= 1e-8
        assert_rel(predict(basis, pf.theta[:, j], Xq), ref.predict(Xq), 1e-8)
        assert_rel(fitted[:, j], ref.predict(X), 1e-8)
        if not weighted:
            sp = RBFInterpolator(X, y, kernel="thin_plate_spline", degree=degree, smoothing=rho)
            assert_rel(predict(basis, pf.theta[:, j], Xq), sp(Xq), 1e-8)
    assert pf.dof[0] == pytest.approx(60.0, rel=1e-8)


def test_all_points_3d_single_target():
    X, y = points(50, d=3, seed=3, t=1)
    basis, _src, _pc, pf = engine(X, y, np.ones(50), X, 1, RHOS[1:])
    Xq = np.random.default_rng(1).uniform(-1, 1, size=(20, 3))
    for j, rho in enumerate(RHOS[1:]):
        ref = ThinPlateSplineRegressor(rho=rho).fit(X, y[:, 0])
        assert_rel(predict(basis, pf.theta[:, j], Xq)[:, 0], ref.predict(Xq), 1e-8)


# --------------------------------------------------------------------------
# Criteria against naive refits with the same centres
# --------------------------------------------------------------------------
def small_problem(degree, seed=0):
    X, y = points(45, seed=seed)
    X = np.vstack([X, X[:5], X[:2]])  # duplicate sites
    y = np.vstack([y, y[:5] + 0.1, y[:2] - 0.05])
    w = np.random.default_rng(seed + 1).uniform(0.5, 2.0, X.shape[0])
    w[3] = 0.0  # a zero weight: predicted, never fitted
    Xu, _ = unique_rows(X)
    centers = Xu[lr.select_centers(Xu, 14, np.random.RandomState(seed))]
    return X, y, w, centers


@pytest.mark.parametrize("degree", [1, 2])
def test_full_criteria_match_naive(degree):
    X, y, w, centers = small_problem(degree)
    rhos = np.array([0.0, 1e-3, 1e-1, 10.0])
    basis, src, pc, pf = engine(X, y, w, centers, degree, rhos)
    _, group_of = unique_rows(X)
    res = lr.path_criteria(src, pc, pf, rhos, "squared", group_of)
    Z = lr.design_rows(basis, X)
    S = penalty(basis)
    n_pos = int(np.sum(w > 0))
    for j, rho in enumerate(rhos):
        theta = naive_fit(Z, w, y, S, rho)
        assert_rel(pf.theta[:, j], theta, 1e-8)
        fit = Z @ theta
        assert_rel(res["fitted_values"][:, j], fit, 1e-8)
        H = Z @ np.linalg.solve(Z.T @ (w[:, None] * Z) + rho * S, Z.T * w)
        dof = np.trace(H)
        assert res["effective_dof"][j] == pytest.approx(dof, rel=1e-8)
        rss = (w[:, None] * (y - fit) ** 2).sum(axis=0)
        assert_rel(pf.rss[j], rss, 1e-8)
        gcv = n_pos * rss.mean() / (n_pos - dof) ** 2
        assert res["gcv"][j] == pytest.approx(gcv, rel=1e-8)
        assert res["training_error"][j] == pytest.approx(((y - fit) ** 2).mean(), rel=1e-8)
        # exact LOO: leave out each location with all its copies
        loo = np.empty_like(y)
        for g in np.unique(group_of):
            out = group_of == g
            if w[out].sum() == 0:
                loo[out] = fit[out]
                continue
            keep = ~out
            th = naive_fit(Z[keep], w[keep], y[keep], S, rho)
            loo[out] = Z[out] @ th
        assert res["loo_error"][j] == pytest.approx(((y - loo) ** 2).mean(), rel=1e-8)


@pytest.mark.parametrize("size_scaling", [False, True])
@pytest.mark.parametrize("loss", ["absolute", "squared"])
def test_bootstrap_criteria_match_naive(size_scaling, loss):
    from skrbf._core._bootstrap import OOBAccumulator, summarize

    X, y, w, centers = small_problem(1, seed=3)
    rhos = np.array([1e-3, 1e-1, 10.0])
    basis, src, pc, pf = engine(X, y, w, centers, 1, rhos)
    _, group_of = unique_rows(X)
    res = lr.path_criteria(src, pc, pf, rhos, loss, group_of)
    splits = draw_bootstrap(X.shape[0], 12, np.random.RandomState(0))
    pieces = lr.lowrank_bootstrap(src, basis, splits, rhos, loss, size_scaling=size_scaling)
    Z = lr.design_rows(basis, X)
    S = penalty(basis)
    N = X.shape[0]
    fn = (lambda a, b: np.abs(a - b)) if loss == "absolute" else (lambda a, b: (a - b) ** 2)
    sums = np.zeros((N, rhos.size))
    counts = np.zeros(N)
    split_means = []
    acc = OOBAccumulator(N, rhos.size)
    for (train, test), (test2, losses) in zip(splits, pieces, strict=True):
        np.testing.assert_array_equal(test, test2)
        naive = np.empty((test.size, rhos.size))
        for j, rho in enumerate(rhos):
            r = rho * len(train) / N if size_scaling else rho
            th = naive_fit(Z[train], w[train], y[train], S, r)
            naive[:, j] = fn(y[test], Z[test] @ th).mean(axis=1)
        assert_rel(losses, naive, 1e-8)
        sums[test] += naive
        counts[test] += 1
        split_means.append(naive.mean(axis=0))
        acc.add(test, losses)
    s = summarize(acc, res["training_error"], res["no_information_error"])
    tested = counts > 0
    err1 = (sums[tested] / counts[tested, None]).mean(axis=0)
    err = res["training_error"]
    fit = res["fitted_values"]
    gamma = np.array([fn(y[:, None, :], fit[None, :, j, :]).mean() for j in range(rhos.size)])
    assert_rel(res["no_information_error"], gamma, 1e-8)
    assert_rel(s["bootstrap_loo_error"], err1, 1e-8)
    assert_rel(s["error_632"], 0.368 * err + 0.632 * err1, 1e-8)
    assert_rel(s["split_mean_error"], np.mean(split_means, axis=0), 1e-8)
    # .632+ (Efron & Tibshirani 1997, Eqs. 27-32)
    e1p = np.minimum(err1, gamma)
    R = np.where((err1 > err) & (gamma > err), (e1p - err) / (gamma - err), 0.0)
    R = np.clip(R, 0, 1)
    wgt = 0.632 / (1 - 0.368 * R)
    assert_rel(s["error_632plus"], (1 - wgt) * err + wgt * e1p, 1e-8)


def test_bootstrap_same_for_every_n_jobs():
    X, y, w, centers = small_problem(1, seed=4)
    rhos = np.array([1e-2, 1.0])
    basis, src, _, _ = engine(X, y, w, centers, 1, rhos)
    splits = draw_bootstrap(X.shape[0], 6, np.random.RandomState(1))
    runs = [
        lr.lowrank_bootstrap(src, basis, splits, rhos, "squared", n_jobs=n) for n in (None, 1, 2)
    ]
    for other in runs[1:]:
        for (_, a), (_, b) in zip(runs[0], other, strict=True):
            np.testing.assert_array_equal(a, b)


def test_bootstrap_threads_for_n_jobs_none_and_bit_identical(monkeypatch):
    """n_jobs=None runs the splits on default_n_threads() threads (taken
    before the one-thread BLAS limit, inside which it would be 1), with the
    same bits for every thread count and every n_jobs."""
    from threadpoolctl import threadpool_limits

    from skrbf._core import _kernel

    X, y, w, centers = small_problem(1, seed=4)
    rhos = np.array([1e-2, 1.0])
    basis, src, _, _ = engine(X, y, w, centers, 1, rhos)
    splits = draw_bootstrap(X.shape[0], 6, np.random.RandomState(1))
    ref = lr.lowrank_bootstrap(src, basis, splits, rhos, "squared", n_jobs=1)
    seen = []
    real = lr.run_chunks

    def spy(work, starts, n_threads=None):
        seen.append((len(starts), n_threads))
        return real(work, starts, n_threads)

    monkeypatch.setattr(lr, "run_chunks", spy)
    for cores in (1, 2, 3, 4):
        monkeypatch.setattr(_kernel, "available_cores", lambda c=cores: c)
        seen.clear()
        with threadpool_limits(limits=4, user_api="blas"):
            if _kernel.blas_thread_limit() not in (None, 4):  # pragma: no cover
                pytest.skip("the BLAS does not accept a limit of 4 threads")
            got = lr.lowrank_bootstrap(src, basis, splits, rhos, "squared", n_jobs=None)
        assert seen[0] == (len(splits), cores)
        for (ta, a), (tb, b) in zip(ref, got, strict=True):
            np.testing.assert_array_equal(ta, tb)
            np.testing.assert_array_equal(a, b)


def test_singular_gram_bootstrap_set():
    """Fewer distinct rows than basis functions: rho > 0 still has one solution."""
    X, y = points(40, seed=6)
    centers = X[:25]
    rhos = np.array([1e-2, 1.0])
    train = np.arange(12)
    basis, _src, _pc, pf = engine(X[train], y[train], np.ones(12), centers, 1, rhos)
    Z = lr.design_rows(basis, X[train])
    for j, rho in enumerate(rhos):
        th = naive_fit(Z, np.ones(12), y[train], penalty(basis), rho)
        assert_rel(Z @ pf.theta[:, j], Z @ th, 1e-7)
        assert np.all(np.isfinite(pf.theta[:, j]))


# --------------------------------------------------------------------------
# Streaming
# --------------------------------------------------------------------------
def test_chunked_equals_unchunked(monkeypatch):
    # the reference in one chunk (the default splits even small data into
    # _N_GROUPS chunks, for the threads)
    monkeypatch.setattr(lr, "_MIN_CHUNK_ROWS", 10**9)
    X, y = points(3000, seed=8)
    w = np.random.default_rng(2).uniform(0.5, 2.0, 3000)
    rng = np.random.RandomState(0)
    idx = lr.select_centers(X, 120, rng)
    rhos = np.array([1e-4, 1e-2, 1.0])
    Xq = X[:200]
    ref = None
    for kw in ({"chunk_bytes": 1 << 30}, {"chunk_bytes": 20_000}, {"hold": True}):
        basis, src, _pc, pf = engine(X, y, w, X[idx], 1, rhos, n_basis=60, **kw)
        got = np.stack([predict(basis, pf.theta[:, j], Xq) for j in range(rhos.size)])
        if ref is None:
            ref = got
            assert len(src.index_chunks()) == 1
            monkeypatch.undo()
        else:
            assert_rel(got, ref, 1e-10)


def test_small_data_split_for_threads_same_result_for_every_thread_count():
    # 5000 rows: at least _N_GROUPS chunks (the accumulators run on threads
    # even for a small fit), fixed by the rows, so the factor and the fit are
    # bit-identical for every number of threads.
    X, y = points(5000, seed=21)
    w = np.random.default_rng(4).uniform(0.5, 2.0, 5000)
    idx = lr.select_centers(X, 100, np.random.RandomState(0))
    basis = lr.make_basis(X[idx], polynomial_powers(2, 1), 50)
    src = lr.RowSource(basis, X, y, w)
    chunks = src.index_chunks()
    assert len(chunks) >= lr._N_GROUPS
    assert min(c.stop - c.start for c in chunks[:-1]) >= lr._MIN_CHUNK_ROWS
    assert len(lr.RowSource(basis, X[:1500], y[:1500], w[:1500]).index_chunks()) == 2
    ref = lr.accumulate(src, n_threads=1)
    for n_threads in (2, 3, 4):
        got = lr.accumulate(src, n_threads=n_threads)
        np.testing.assert_array_equal(got.R, ref.R)
        np.testing.assert_array_equal(got.f, ref.f)
        np.testing.assert_array_equal(got.r0, ref.r0)
    held = lr.RowSource(basis, X, y, w, hold=True)
    assert_rel(held.Z, lr.design_rows(basis, X), 1e-13)  # other blocks: rounding only
    assert_rel(lr.accumulate(held).R, ref.R, 1e-12)


def _gram_and_qr(X, y, w, centers, n_basis):
    basis = lr.make_basis(centers, polynomial_powers(X.shape[1], 1), n_basis)
    src = lr.RowSource(basis, X, y, w, chunk_bytes=50_000)
    return basis, src, lr._accumulate(src, None, 2, gram=True), lr.accumulate(src, method="qr")


def test_gram_factor_used_for_smooth_fits_and_equal_to_tsqr():
    # A smooth basis on noisy data (the large-N use): the Gram passes the
    # accuracy test and gives the QR updates' fit to rounding.
    X, y = points(4000, seed=11)
    w = np.random.default_rng(3).uniform(0.5, 2.0, 4000)
    idx = lr.select_centers(X, 120, np.random.RandomState(0))
    basis, src, gram, qr = _gram_and_qr(X, y, w, X[idx], 60)
    assert gram is not None and len(src.index_chunks()) > 4
    auto = lr.accumulate(src)  # method="auto" takes the Gram
    np.testing.assert_array_equal(auto.R, gram.R)
    rhos = np.array([1e-6, 1e-3, 1e-1, 10.0])
    Xq = X[:300]
    for fac in (gram, auto):
        pa, pb = lr.path(lr.pencil(fac, basis), rhos), lr.path(lr.pencil(qr, basis), rhos)
        for j in range(rhos.size):
            got, ref = predict(basis, pa.theta[:, j], Xq), predict(basis, pb.theta[:, j], Xq)
            assert_rel(got, ref, 1e-10)
        assert_rel(pa.dof, pb.dof, 1e-10)
        assert_rel(pa.rss, pb.rss, 1e-10)
    assert_rel(gram.R.T @ gram.R, qr.R.T @ qr.R, 1e-12)


def test_gram_refused_when_it_would_lose_accuracy():
    # Centres at all points (near-interpolating, cond(R_eq) huge) and data in
    # the span (r0 ~ 0): the Gram is refused and "auto" is the QR factor.
    X, y = points(300, seed=12)
    w = np.ones(300)
    _, src, gram, qr = _gram_and_qr(X, y, w, X, None)
    assert gram is None
    np.testing.assert_array_equal(lr.accumulate(src).R, qr.R)
    P = np.column_stack([np.ones(300), X])  # y in the span: r0 = 0
    _, src, gram, qr = _gram_and_qr(X, P @ [[1.0], [2.0], [-1.0]], w, X[::5], 30)
    assert gram is None
    np.testing.assert_array_equal(lr.accumulate(src).f, qr.f)


def test_centers_do_not_depend_on_order_of_chunks():
    X, _ = points(5000, seed=9)
    a = lr.select_centers(X, 50, np.random.RandomState(3))
    b = lr.select_centers(X, 50, np.random.RandomState(3))
    np.testing.assert_array_equal(a, b)
    assert np.unique(a).size == 50


def test_eigen_truncation_reduces_penalised_functions():
    X, _ = points(200, seed=10)
    powers = polynomial_powers(2, 1)
    full = lr.make_basis(X, powers)
    cut = lr.make_basis(X, powers, 40)
    assert full.n_basis == 200 and cut.n_basis == 40
    np.testing.assert_allclose(cut.penalty, full.penalty[:37], rtol=1e-10)
    # side conditions: P_c^T M = 0
    from skrbf._core._kernel import polynomial_matrix

    assert np.abs(polynomial_matrix(X, powers).T @ cut.M).max() < 1e-12


# --------------------------------------------------------------------------
# Conditioning
# --------------------------------------------------------------------------
def test_near_duplicate_centres_warn_and_stay_finite():
    X, y = points(100, seed=11)
    centers = np.vstack([X[:20], X[:5] + 1e-13])
    with pytest.warns(ConditioningWarning):
        basis, _src, _pc, pf = engine(X, y, np.ones(100), centers, 1, RHOS)
    assert basis.n_basis < 25
    assert np.all(np.isfinite(pf.theta)) and np.all(np.isfinite(pf.rss))


def test_near_duplicate_points_as_centres_warn_and_stay_finite():
    """rho = 0 with k = N on near-duplicate points: the vanishing directions go."""
    X, y = points(80, seed=12)
    X = np.vstack([X, X[:3] + 1e-9])
    y = np.vstack([y, y[:3] + 0.01])
    with pytest.warns(ConditioningWarning, match="near-duplicate"):
        basis, src, pc, pf = engine(X, y, np.ones(83), X, 1, np.array([0.0, 1e-2]))
    assert basis.n_basis == 80
    fitted, q = lr.row_path(src, pc, pf)
    assert np.all(np.isfinite(fitted)) and np.all(np.isfinite(q))
    # the distinct points are interpolated, each near-duplicate pair averaged
    assert_rel(fitted[3:80, 0], y[3:80], 1e-6)
    assert_rel(fitted[80:, 0], y[:3] + 0.005, 1e-6)


@pytest.mark.parametrize("weighted", [False, True])
def test_reml_matches_dense_restricted_likelihood(weighted):
    """Differences over rho of -l_R equal the dense mixed-model REML."""
    X, y = points(50, seed=13, t=1)
    w = np.random.default_rng(3).uniform(0.5, 2.0, 50) if weighted else np.ones(50)
    centers = X[lr.select_centers(X, 15, np.random.RandomState(0))]
    rhos = np.array([1e-3, 1e-2, 1e-1, 1.0, 10.0])
    basis, _src, pc, _pf = engine(X, y, w, centers, 1, rhos)
    got = lr.reml_from_path(pc, rhos)
    Z = lr.design_rows(basis, X)
    r = basis.M.shape[1]
    Zp, X0 = Z[:, :r], Z[:, r:]
    N, m = Z.shape[0], X0.shape[1]
    dense = []
    for rho in rhos:
        V = np.diag(1.0 / w) + (Zp / basis.penalty) @ Zp.T / rho
        Vi = np.linalg.inv(V)
        A = X0.T @ Vi @ X0
        beta = np.linalg.solve(A, X0.T @ Vi @ y[:, 0])
        res = y[:, 0] - X0 @ beta
        sig2 = res @ Vi @ res / (N - m)
        ll = (N - m) * np.log(sig2) + np.linalg.slogdet(V)[1] + np.linalg.slogdet(A)[1]
        dense.append(0.5 * ll)
    dense = np.array(dense)
    np.testing.assert_allclose(got - got[0], dense - dense[0], rtol=1e-8, atol=1e-8)
    assert np.isinf(lr.reml_from_path(pc, np.array([0.0]))[0])


@pytest.mark.parametrize("n_c, rows", [(200, 3000), (37, 100_000 // 7)])
def test_fused_design_equals_kernel_times_projection(n_c, rows):
    # several cache blocks (and a ragged last one): the fused evaluation is
    # the kernel matrix times the projection plus the polynomial, written
    # into any (rows, k) view
    from skrbf._core._kernel import polynomial_matrix, tps_kernel

    X, _ = points(rows, seed=21)
    C = X[lr.select_centers(X, n_c, np.random.RandomState(0))]
    basis = lr.make_basis(C, polynomial_powers(2, 1), n_c // 2)
    expected = np.hstack(
        [tps_kernel(X, basis.centers) @ basis.M, polynomial_matrix(X, basis.powers)]
    )
    assert rows > lr._BLOCK_BYTES // (8 * n_c)  # more than one block
    assert_rel(lr.design_rows(basis, X), expected, 1e-13)
    out = np.full((rows, basis.n_basis + 3), np.nan, order="F")
    lr.design_rows(basis, X, out=out[:, 1 : basis.n_basis + 1])
    assert_rel(out[:, 1 : basis.n_basis + 1], expected, 1e-13)
    assert np.isnan(out[:, 0]).all() and np.isnan(out[:, -2:]).all()
    # a row at a centre: phi(0) = 0 exactly, no NaN from log(0)
    assert np.isfinite(lr.design_rows(basis, basis.centers)).all()


def _select_centers_by_rows(Xn, n_centers, rng, oversample=8):
    # the straightforward farthest-point selection select_centers replaces
    n = Xn.shape[0]
    pool_size = min(n, max(oversample * n_centers, n_centers))
    pool = np.sort(rng.choice(n, size=pool_size, replace=False)) if pool_size < n else None
    Xp = Xn if pool is None else Xn[pool]
    chosen = [int(rng.randint(Xp.shape[0]))]
    d2 = ((Xp - Xp[chosen[0]]) ** 2).sum(axis=1)
    for _ in range(1, n_centers):
        chosen.append(int(np.argmax(d2)))
        np.minimum(d2, ((Xp - Xp[chosen[-1]]) ** 2).sum(axis=1), out=d2)
    idx = np.array(chosen) if pool is None else pool[chosen]
    return np.sort(idx)


@pytest.mark.parametrize("d", [1, 2, 3, 5])
@pytest.mark.parametrize("n_centers", [40, 700])
def test_select_centers_equals_row_by_row_selection(d, n_centers):
    # the column-wise squared distances round exactly as the row sums did:
    # the same centres, bit for bit (with and without a pool)
    X = np.random.RandomState(d).normal(size=(2000, d))
    got = lr.select_centers(X, n_centers, np.random.RandomState(3))
    ref = _select_centers_by_rows(X, n_centers, np.random.RandomState(3))
    np.testing.assert_array_equal(got, ref)


def test_fitted_rows_equals_row_path():
    X, y = points(700, seed=23)
    basis = lr.make_basis(
        X[lr.select_centers(X, 80, np.random.RandomState(0))], polynomial_powers(2, 1), 40
    )
    for hold in (False, True):
        src = lr.RowSource(basis, X, y, np.ones(700), chunk_bytes=2**16, hold=hold)
        pc = lr.pencil(lr.accumulate(src), basis)
        pf = lr.path(pc, np.array([1e-3]))
        idx = np.sort(np.random.RandomState(1).choice(700, 300, replace=False))
        ref, _ = lr.row_path(src, pc, pf, idx, want_hat=False)
        assert_rel(lr.fitted_rows(src, pf.theta[:, 0, :], idx), ref[:, 0, :], 1e-12)
        assert_rel(lr.fitted_rows(src, pf.theta[:, 0, :]), lr.row_path(src, pc, pf)[0][:, 0], 1e-12)
        # chunks on threads: the same bits as on one thread
        np.testing.assert_array_equal(
            lr.fitted_rows(src, pf.theta[:, 0, :], idx, n_threads=4),
            lr.fitted_rows(src, pf.theta[:, 0, :], idx, n_threads=1),
        )


# --------------------------------------------------------------------------
# The discretized design: per-cell sufficient statistics
# --------------------------------------------------------------------------
def _naive_cells(X, y, w, lo, width, shape):
    """Per-cell sums by a loop over the rows (the definition of lr.cell_stats)."""
    cells = {}
    for x, yi, wi in zip(X, y, w, strict=True):
        if wi <= 0:
            continue
        idx = tuple(
            int(min(max(np.floor((x[j] - lo[j]) / width), 0), shape[j] - 1)) for j in range(x.size)
        )
        cells.setdefault(idx, []).append((x, yi, wi))
    out = {}
    for idx, rows in cells.items():
        xs = np.array([r[0] for r in rows])
        ys = np.array([r[1] for r in rows])
        ws = np.array([r[2] for r in rows])
        ybar = (ws[:, None] * ys).sum(axis=0) / ws.sum()
        out[np.ravel_multi_index(idx, shape)] = (
            len(rows), ws.sum(), (ws[:, None] * xs).sum(axis=0) / ws.sum(), ybar,
            (ws[:, None] * (ys - ybar) ** 2).sum(axis=0),
        )  # fmt: skip
    return out


@pytest.mark.parametrize("d", [1, 2, 3])
def test_cell_stats_equal_a_naive_loop(d):
    X, y = points(300, d=d, seed=3)
    X = np.vstack([X, X[:20]])  # exact duplicates
    y = np.vstack([y, y[:20] + 0.1])
    w = np.random.default_rng(4).uniform(0.5, 2.0, X.shape[0])
    w[::17] = 0.0
    grid = lr.make_grid(X[w > 0].min(axis=0), X[w > 0].max(axis=0), 6)
    assert max(grid.shape) == 6
    cells = lr.cell_stats(grid, X, y, w)
    ref = _naive_cells(X, y, w, grid.lo, grid.width, grid.shape)
    assert list(cells.key) == sorted(ref)
    sites = lr.cell_sites(grid, cells)
    means = lr.cell_means(cells)
    for j, key in enumerate(cells.key):
        count, W, site, ybar, m2 = ref[key]
        assert cells.count[j] == count
        np.testing.assert_allclose(cells.w[j], W, rtol=1e-13)
        np.testing.assert_allclose(sites[j], site, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(means[j], ybar, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(cells.m2[j], m2, rtol=1e-10, atol=1e-14)
    # each row's cell id is the cell that holds it
    keys = lr.cell_keys(grid, X[w > 0])
    assert set(keys) == set(cells.key)
    assert np.bincount(np.searchsorted(cells.key, keys)).tolist() == cells.count.tolist()


def test_cell_stats_merge_is_chunk_independent():
    X, y = points(2000, seed=5)
    w = np.random.default_rng(6).uniform(0.0, 2.0, X.shape[0])
    grid = lr.make_grid(X.min(axis=0), X.max(axis=0), 9)
    whole = lr.cell_stats(grid, X, y, w)
    for cuts in ([700, 1400], [1, 5, 1999], [1000]):
        parts = [
            lr.cell_stats(grid, *a)
            for a in zip(*(np.split(v, cuts) for v in (X, y, w)), strict=True)
        ]
        merged = parts[0]
        for p in parts[1:]:
            merged = lr.merge_cells(merged, p)
        np.testing.assert_array_equal(merged.key, whole.key)
        np.testing.assert_array_equal(merged.count, whole.count)
        for a, b in zip(merged[2:], whole[2:], strict=True):
            assert_rel(a, b, 1e-12)
    # a large grid (sorted cell ids instead of counting) gives the same cells
    big = lr.make_grid(X.min(axis=0), X.max(axis=0), 3000)
    assert int(np.prod(big.shape)) > 2**22
    a = lr.cell_stats(big, X, y, w)
    assert a.key.size == int((w > 0).sum())  # one point per cell
    np.testing.assert_allclose(
        lr.cell_sites(big, a), X[w > 0][np.argsort(lr.cell_keys(big, X[w > 0]))]
    )


def test_make_grid():
    g = lr.make_grid(np.array([0.0, 0.0]), np.array([2.0, 0.5]), 8)
    assert g.shape == (8, 2) and g.width == 0.25
    g = lr.make_grid(np.array([1.0, 1.0]), np.array([1.0, 1.0]), 8)  # all points equal
    assert g.shape == (1, 1)
    with pytest.raises(ValueError, match="2\\*\\*62 cells"):
        lr.make_grid(np.zeros(8), np.ones(8), 300)


def test_normalize_of_repeated_rows_without_forming_them():
    from skrbf._core._fit import normalize

    rng = np.random.default_rng(11)
    sites = rng.normal(size=(40, 3)) * 1e3 + 5e6
    counts = rng.integers(1, 6, size=40)
    a = normalize(sites, counts=counts)
    b = normalize(np.repeat(sites, counts, axis=0))
    np.testing.assert_allclose(a.shift, b.shift, rtol=1e-14)
    np.testing.assert_allclose(a.scale, b.scale, rtol=1e-12)
    ones = normalize(sites, counts=np.ones(40))
    np.testing.assert_allclose(ones.shift, normalize(sites).shift, rtol=1e-14)
