"""The rho-path engine against explicit ThinPlateSplineRegressor fits.

Points lie in [-1, 1]^d, the coordinates the engine works in, so a rho given
to the engine and to the regressor means the same (the regressor's internal
normalisation is exactly equivariant).
"""

import numpy as np
import pytest
from scipy import linalg

from skrbf import ThinPlateSplineRegressor
from skrbf._core._kernel import polynomial_matrix, polynomial_powers, tps_kernel
from skrbf._core._path import (
    Grouped,
    bootstrap_path,
    bootstrap_paths,
    decompose,
    path_coefficients,
    path_hat_diag,
    path_mu,
    path_polynomial,
    path_predict,
    path_trace_hat,
    rho_grid_from_spectrum,
)
from skrbf.model_selection import BootstrapLOOSplitter

RHOS = np.array([0.0, 1e-4, 1e-2, 1.0, 100.0])


def points(n, d, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(n, d))
    y = np.column_stack([np.sin(2.0 * X.sum(axis=1)), np.cos(3.0 * X[:, 0]) * X[:, -1]])
    return X, y + 0.05 * rng.normal(size=y.shape)


def system(X, degree):
    powers = polynomial_powers(X.shape[1], degree)
    return tps_kernel(X), polynomial_matrix(X, powers), powers


def fit(X, y, rho, degree, w=None):
    return ThinPlateSplineRegressor(rho=rho, degree=degree).fit(X, y, sample_weight=w)


def assert_rel(actual, expected, rtol, err_msg=""):
    """Agreement relative to the largest entry of ``expected``."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale, err_msg=err_msg)


def naive_loss(loss, y_true, y_pred):
    if loss == "absolute":
        out = np.abs(y_true - y_pred)
    elif loss == "squared":
        out = (y_true - y_pred) ** 2
    else:
        out = np.asarray(loss(y_true, y_pred), dtype=float)
    return out.mean(axis=1) if out.ndim == 2 else out


def log_cosh(y_true, y_pred):
    return np.log(np.cosh(y_true - y_pred))


# ------------------------------------------------ one problem, every rho
@pytest.mark.parametrize(("d", "degree"), [(1, 1), (2, 1), (2, 2), (3, 2)])
@pytest.mark.parametrize("weighted", [False, True])
def test_path_equals_regressor_fits(d, degree, weighted):
    X, y = points(40, d, seed=10 * d + degree)
    Xq, _ = points(17, d, seed=99)
    K, P, powers = system(X, degree)
    w = np.random.default_rng(1).uniform(0.3, 4.0, size=X.shape[0]) if weighted else None
    dvec = None if w is None else np.sqrt(w)
    sp = decompose(K, P, y, dvec)
    c = path_coefficients(sp, RHOS)
    mu = path_mu(sp, c)
    a = path_polynomial(sp, c)
    F = path_predict(sp, c, a, tps_kernel(Xq, X), polynomial_matrix(Xq, powers))
    n, m = P.shape
    assert c.shape == (n - m, RHOS.size, 2)
    assert mu.shape == (n, RHOS.size, 2) and a.shape == (m, RHOS.size, 2)
    assert F.shape == (17, RHOS.size, 2)
    dd = np.ones(n) if dvec is None else dvec
    for r, rho in enumerate(RHOS):
        reg = fit(X, y, rho, degree, w)
        np.testing.assert_array_equal(reg.poly_powers_, powers)
        assert_rel(F[:, r], reg.predict(Xq), 1e-8, f"predict rho={rho}")
        assert_rel(dd[:, None] * mu[:, r], reg.rbf_coef_, 1e-8, f"lambda rho={rho}")
        assert_rel(a[:, r], reg.poly_coef_, 1e-8, f"poly rho={rho}")
        # residual on the training points: y - s = rho mu / d
        fitted = y - rho * mu[:, r] / dd[:, None]
        assert_rel(fitted, reg.predict(X), 1e-8, f"fitted rho={rho}")


def hat_matrix(X, rho, degree, w=None):
    """H[:, j] = fit(X, e_j).predict(X)."""
    n = X.shape[0]
    return np.column_stack([fit(X, np.eye(n)[j], rho, degree, w).predict(X) for j in range(n)])


@pytest.mark.parametrize(("d", "degree"), [(2, 1), (2, 2), (1, 2)])
@pytest.mark.parametrize("weighted", [False, True])
def test_hat_diagonal_and_trace_equal_explicit_hat_matrix(d, degree, weighted):
    X, y = points(30, d, seed=3 + d + degree)
    K, P, _ = system(X, degree)
    w = np.random.default_rng(2).uniform(0.5, 2.0, size=X.shape[0]) if weighted else None
    sp = decompose(K, P, y[:, :1], None if w is None else np.sqrt(w))
    hd = path_hat_diag(sp, RHOS)
    tr = path_trace_hat(sp, RHOS)
    assert hd.shape == (30, RHOS.size) and tr.shape == (RHOS.size,)
    for r, rho in enumerate(RHOS):
        H = hat_matrix(X, rho, degree, w)
        np.testing.assert_allclose(tr[r], np.trace(H), rtol=1e-8)
        if rho > 0:
            np.testing.assert_allclose(rho * hd[:, r], 1.0 - np.diag(H), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(tr[0], 30.0, rtol=1e-10)  # rho = 0 interpolates


@pytest.mark.parametrize("degree", [1, 2])
def test_rippa_leave_one_out_equals_refits(degree):
    """e_i = mu_i / (d_i hat_diag_i) is y_i minus the fit without point i (rho = 0 too)."""
    X, y = points(28, 2, seed=7 + degree)
    K, P, _ = system(X, degree)
    sp = decompose(K, P, y)
    mu = path_mu(sp, path_coefficients(sp, RHOS))
    e = mu / path_hat_diag(sp, RHOS)[:, :, None]
    for r, rho in enumerate(RHOS):
        expected = np.array(
            [
                y[i]
                - fit(np.delete(X, i, 0), np.delete(y, i, 0), rho, degree).predict(X[i : i + 1])[0]
                for i in range(X.shape[0])
            ]
        )
        assert_rel(e[:, r], expected, 1e-8, f"rho={rho}")


# --------------------------------------------------------------- batches
@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("per_problem_rhos", [False, True])
def test_batched_equals_one_by_one(degree, weighted, per_problem_rhos):
    n_problems, n = 5, 26
    data = [points(n, 2, seed=40 + b) for b in range(n_problems)]
    Xq = [points(9, 2, seed=60 + b)[0] for b in range(n_problems)]
    powers = polynomial_powers(2, degree)
    K = np.stack([tps_kernel(X) for X, _ in data])
    P = np.stack([polynomial_matrix(X, powers) for X, _ in data])
    y = np.stack([yy for _, yy in data])
    rng = np.random.default_rng(5)
    d = np.sqrt(rng.uniform(0.5, 2.0, size=(n_problems, n))) if weighted else None
    rhos = (
        np.stack([RHOS * (1.0 + 0.5 * b) for b in range(n_problems)]) if per_problem_rhos else RHOS
    )
    Kq = np.stack([tps_kernel(q, X) for q, (X, _) in zip(Xq, data, strict=True)])
    Pq = np.stack([polynomial_matrix(q, powers) for q in Xq])
    sp = decompose(K, P, y, d)
    c = path_coefficients(sp, rhos)
    mu, a = path_mu(sp, c), path_polynomial(sp, c)
    F = path_predict(sp, c, a, Kq, Pq)
    hd, tr = path_hat_diag(sp, rhos), path_trace_hat(sp, rhos)
    assert F.shape == (n_problems, 9, RHOS.size, 2)
    for b in range(n_problems):
        r_b = rhos[b] if per_problem_rhos else rhos
        sp1 = decompose(K[b], P[b], y[b], None if d is None else d[b])
        c1 = path_coefficients(sp1, r_b)
        mu1, a1 = path_mu(sp1, c1), path_polynomial(sp1, c1)
        assert_rel(mu[b], mu1, 1e-10, "mu")
        assert_rel(a[b], a1, 1e-10, "a")
        assert_rel(F[b], path_predict(sp1, c1, a1, Kq[b], Pq[b]), 1e-10, "predict")
        assert_rel(hd[b], path_hat_diag(sp1, r_b), 1e-10, "hat diag")
        assert_rel(tr[b], path_trace_hat(sp1, r_b), 1e-10, "trace")
        # and the batch member is the regressor's fit
        for r in (0, 2):
            w = None if d is None else d[b] ** 2
            reg = fit(data[b][0], data[b][1], float(r_b[r]), degree, w)
            assert_rel(F[b, :, r], reg.predict(Xq[b]), 1e-8, "regressor")


# ------------------------------------------------------- the rho grid
def test_rho_grid_from_spectrum_spans_the_explicit_spectrum():
    X, y = points(35, 2, seed=12)
    K, P, _ = system(X, 1)
    sp = decompose(K, P, y)
    Q, _ = linalg.qr(P)  # full Q; the last n - m columns span the null space of P^T
    Q2 = Q[:, P.shape[1] :]
    ev = np.linalg.eigvalsh(Q2.T @ K @ Q2)
    np.testing.assert_allclose(np.sort(sp.ev), ev, rtol=1e-9, atol=1e-12 * ev.max())
    grid = rho_grid_from_spectrum(sp.ev, 12)
    assert grid.shape == (12,) and grid[0] == 0.0
    np.testing.assert_allclose(grid[1], ev.min() / 10.0, rtol=1e-9)
    np.testing.assert_allclose(grid[-1], ev.max() * 100.0, rtol=1e-9)
    np.testing.assert_allclose(np.diff(np.log(grid[1:])), np.log(grid[2] / grid[1]), rtol=1e-9)


# ------------------------------------------------- bootstrap through the engine
def make_problem(X, y, degree, w=None, group_of=None, Xu=None):
    """Grouped for samples X (or distinct locations Xu with a sample map)."""
    if Xu is None:
        Xu, group_of = X, np.arange(X.shape[0])
    powers = polynomial_powers(Xu.shape[1], degree)
    n = y.shape[0]
    trivial = w is None and Xu.shape[0] == n
    w = np.ones(n) if w is None else w
    return Grouped(tps_kernel(Xu), polynomial_matrix(Xu, powers), group_of, y, w, trivial)


def naive_split_losses(X, y, degree, splits, rhos, loss, w=None, size_scaling=False):
    """out[b] of shape (len(test), R) by one regressor refit per split and rho."""
    N = X.shape[0]
    out = []
    for train, test in splits:
        cols = []
        for rho in rhos:
            r = rho * len(train) / N if size_scaling else rho
            reg = fit(X[train], y[train], r, degree, None if w is None else w[train])
            cols.append(naive_loss(loss, y[test], reg.predict(X[test])))
        out.append(np.column_stack(cols))
    return out


def problem_set(n_targets=1):
    """Problems of different sizes (bootstrap sets ~13 to ~100 distinct points)."""
    rng = np.random.default_rng(20)
    specs = []
    for n, seed in ((20, 1), (45, 2), (160, 3), (33, 4)):
        X, y = points(n, 2, seed=seed)
        specs.append({"X": X, "y": y, "w": None, "group_of": None, "Xu": None})
    # weighted (one zero weight) and with exact duplicate rows
    X, y = points(40, 2, seed=5)
    w = rng.uniform(0.5, 3.0, size=40)
    w[7] = 0.0
    specs.append({"X": X, "y": y, "w": w, "group_of": None, "Xu": None})
    Xu, _ = points(30, 2, seed=6)
    group_of = np.concatenate([np.arange(30), rng.integers(0, 30, size=15)])
    Xs = Xu[group_of]
    ys = points(45, 2, seed=7)[1]
    specs.append({"X": Xs, "y": ys, "w": None, "group_of": group_of, "Xu": Xu})
    X, y = points(130, 2, seed=8)  # weighted and large: the weighted tridiagonal path
    specs.append(
        {"X": X, "y": y, "w": rng.uniform(0.5, 2.0, size=130), "group_of": None, "Xu": None}
    )
    for spec in specs:
        spec["y"] = spec["y"][:, :n_targets]
    return specs


def setup_problems(n_targets):
    specs = problem_set(n_targets)
    degree = 1
    problems = [make_problem(s["X"], s["y"], degree, s["w"], s["group_of"], s["Xu"]) for s in specs]
    splits = [
        list(BootstrapLOOSplitter(5, random_state=p).split(s["X"])) for p, s in enumerate(specs)
    ]
    return specs, problems, splits, degree


@pytest.fixture(scope="module")
def bootstrap_setup():
    return setup_problems(1)


@pytest.fixture(scope="module")
def naive_bootstrap_losses(bootstrap_setup):
    """The naive refits' split losses of each problem for a loss, made once per loss
    (they do not depend on how the engine batches the problems)."""
    specs, _, splits, degree = bootstrap_setup
    cache = {}

    def get(loss):
        if loss not in cache:
            cache[loss] = [
                naive_split_losses(s["X"], s["y"], degree, splits[p], RHOS, loss, s["w"])
                for p, s in enumerate(specs)
            ]
        return cache[loss]

    return get


@pytest.mark.parametrize("batch_max_n", [10, 1000, 96])  # tridiagonal, stacked, mixed
@pytest.mark.parametrize("loss", ["absolute", "squared", log_cosh])
def test_bootstrap_paths_equal_naive_refits(
    bootstrap_setup, naive_bootstrap_losses, batch_max_n, loss
):
    specs, problems, splits, _ = bootstrap_setup
    out = bootstrap_paths(problems, splits, RHOS, loss, batch_max_n=batch_max_n)
    assert len(out) == len(problems)
    for p in range(len(specs)):
        expected = naive_bootstrap_losses(loss)[p]
        assert len(out[p]) == len(splits[p])
        for b, (_, test) in enumerate(splits[p]):
            assert out[p][b].shape == (test.size, RHOS.size)
            assert_rel(out[p][b], expected[b], 1e-8, f"problem {p} split {b}")


def test_tridiagonal_and_stacked_paths_agree(bootstrap_setup):
    _, problems, splits, _ = bootstrap_setup
    rhos = np.concatenate([[0.0], np.geomspace(1e-6, 1e3, 12)])
    tri = bootstrap_paths(problems, splits, rhos, "squared", batch_max_n=10)
    stacked = bootstrap_paths(problems, splits, rhos, "squared", batch_max_n=1000)
    for p in range(len(problems)):
        for b in range(len(splits[p])):
            assert_rel(tri[p][b], stacked[p][b], 1e-9, f"problem {p} split {b}")


def test_bootstrap_paths_per_problem_rhos_and_size_scaling(bootstrap_setup):
    specs, problems, splits, degree = bootstrap_setup
    rhos = np.stack([RHOS * (1.0 + p) for p in range(len(problems))])
    for scaling in (False, True):
        out = bootstrap_paths(
            problems, splits, rhos, "absolute", size_scaling=scaling, batch_max_n=50
        )
        for p, s in enumerate(specs):
            expected = naive_split_losses(
                s["X"], s["y"], degree, splits[p], rhos[p], "absolute", s["w"], scaling
            )
            for b in range(len(splits[p])):
                assert_rel(out[p][b], expected[b], 1e-8, f"problem {p} split {b}")


@pytest.mark.parametrize("n_jobs", [None, 1, 2])
def test_bootstrap_paths_do_not_depend_on_n_jobs(bootstrap_setup, n_jobs):
    _, problems, splits, _ = bootstrap_setup
    ref = bootstrap_paths(problems, splits, RHOS, "absolute", n_jobs=1)
    out = bootstrap_paths(problems, splits, RHOS, "absolute", n_jobs=n_jobs)
    for p in range(len(problems)):
        for b in range(len(splits[p])):
            np.testing.assert_array_equal(out[p][b], ref[p][b])


def test_bootstrap_path_is_bootstrap_paths_of_one_problem(bootstrap_setup):
    _, problems, splits, _ = bootstrap_setup
    pairs = bootstrap_path(problems[1], splits[1], RHOS, "squared")
    many = bootstrap_paths([problems[1]], [splits[1]], RHOS, "squared")[0]
    for (test, losses), (_, expected_test), ls in zip(pairs, splits[1], many, strict=True):
        np.testing.assert_array_equal(test, expected_test)
        np.testing.assert_array_equal(losses, ls)


@pytest.mark.parametrize(
    "batch_max_n",
    [
        1000,
        10,
    ],
)
def test_bootstrap_paths_multi_target(batch_max_n):
    specs, problems, splits, degree = setup_problems(2)
    out = bootstrap_paths(problems, splits, RHOS, "absolute", batch_max_n=batch_max_n)
    for p, s in enumerate(specs):
        assert s["y"].shape[1] == 2
        expected = naive_split_losses(s["X"], s["y"], degree, splits[p], RHOS, "absolute", s["w"])
        for b in range(len(splits[p])):
            assert_rel(out[p][b], expected[b], 1e-8, f"problem {p} split {b}")


@pytest.mark.parametrize("mix", ["degree", "targets"])
def test_bootstrap_paths_mixed_problems(mix):
    X1, y1 = points(30, 2, seed=30)
    X2, y2 = points(30, 2, seed=31)
    deg2 = 2 if mix == "degree" else 1
    if mix == "targets":
        y2 = y2[:, :1]
    problems = [make_problem(X1, y1, 1), make_problem(X2, y2, deg2)]
    split = [(np.arange(20), np.arange(20, 30))]
    out = bootstrap_paths(problems, [split, split], RHOS, "absolute")
    for p, (X, y, deg) in enumerate(((X1, y1, 1), (X2, y2, deg2))):
        expected = naive_split_losses(X, y, deg, split, RHOS, "absolute")
        assert_rel(out[p][0], expected[0], 1e-8)
