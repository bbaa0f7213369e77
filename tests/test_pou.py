"""PartitionOfUnityTPSRegressor / PartitionOfUnityTPSCV against exact and naive references."""

import warnings
from unittest import mock

import joblib
import numpy as np
import pytest
import threadpoolctl
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.utils.estimator_checks import parametrize_with_checks

from skrbf import (
    PartitionOfUnityTPSCV,
    PartitionOfUnityTPSRegressor,
    ThinPlateSplineCV,
    ThinPlateSplineRegressor,
    _pou,
)
from skrbf._core._blend import normalize_weights, patch_weight
from skrbf._core._kernel import default_n_threads
from skrbf._core._patches import (
    COVER_Q2,
    EVAL_RUN_CELLS,
    build_cover,
    covering_patches,
    evaluation_subset,
    query_weights,
)

# The check fits 15 samples with 30 features: a degree-1 spline needs 31
# affinely independent points (see tests/test_common.py), so fit raises.
_TOO_FEW_POINTS = (
    "needs n_features + 1 affinely independent points; the check has 30 features "
    "and at most 15 samples"
)
# The check fits 11 samples with 10 features: exactly the 11 terms of the
# linear polynomial, which interpolates them. Leaving a point out leaves the
# polynomial undetermined, and n - trace(H) = 0, so the leave-one-out error
# and GCV are undefined (NaN) on every rho, and the CV raises the ValueError
# "criterion ... is undefined on every candidate of the grid".
_AS_MANY_POINTS_AS_TERMS = (
    "11 samples in 10 features: the polynomial interpolates them, so LOO and GCV "
    "are undefined on every rho"
)

EXPECTED = {
    "check_sample_weight_equivalence_on_dense_data": _TOO_FEW_POINTS,
}


def _expected_failed(est):
    if isinstance(est, PartitionOfUnityTPSCV):
        return {**EXPECTED, "check_regressor_multioutput": _AS_MANY_POINTS_AS_TERMS}
    return EXPECTED


@parametrize_with_checks(
    [
        PartitionOfUnityTPSRegressor(),
        PartitionOfUnityTPSRegressor(rho=0.1, patch_size=12, overlap=2.0),
        PartitionOfUnityTPSCV(rhos=[0.0, 0.1, 1.0]),
        PartitionOfUnityTPSCV(patch_size=12, overlap=2.0, criterion="gcv"),
    ],
    expected_failed_checks=_expected_failed,
)
def test_sklearn_compatible(estimator, check):
    check(estimator)


def _surface(n, d=2, t=1, seed=0, noise=0.05):
    rng = np.random.default_rng(seed)
    X = rng.uniform(size=(n, d))
    f = np.sin(4 * X[:, :1]) * np.cos(3 * X[:, -1:]) * np.arange(1, t + 1)
    y = f + noise * rng.standard_normal((n, t))
    return X, (y[:, 0] if t == 1 else y)


# ------------------------------------------------------------ one patch
@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("t", [1, 3])
@pytest.mark.parametrize("weighted", [False, True])
def test_one_patch_equals_the_exact_spline(degree, t, weighted):
    X, y = _surface(60, t=t, seed=degree + t)
    X = np.vstack([X, X[:5]])  # duplicates
    y = np.concatenate([y, y[:5] + 0.1])
    w = np.random.default_rng(1).uniform(0.5, 2.0, X.shape[0]) if weighted else None
    Xq = np.random.default_rng(2).uniform(-0.5, 1.5, size=(50, 2))
    for rho in (0.0, 1e-3, 0.1):
        pou = PartitionOfUnityTPSRegressor(rho, patch_size=100, degree=degree)
        pou.fit(X, y, sample_weight=w)
        tps = ThinPlateSplineRegressor(rho, degree=degree).fit(X, y, sample_weight=w)
        assert pou.n_patches_ == 1
        assert_allclose(pou.predict(Xq), tps.predict(Xq), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("criterion", ["loo", "gcv"])
def test_one_patch_cv_equals_thin_plate_spline_cv(criterion):
    X, y = _surface(80, t=2, seed=3)
    w = np.random.default_rng(4).uniform(0.5, 2.0, 80)
    rhos = np.concatenate([[0.0], np.geomspace(1e-6, 1.0, 12)])
    for loss in ("absolute", "squared"):
        pou = PartitionOfUnityTPSCV(rhos, patch_size=200, criterion=criterion, loss=loss)
        pou.fit(X, y, sample_weight=w)
        tps = ThinPlateSplineCV(rhos, criterion=criterion, loss=loss).fit(X, y, sample_weight=w)
        for col in ("loo_error", "gcv", "training_error", "effective_dof"):
            assert_allclose(
                pou.cv_results_[col], tps.cv_results_[col], rtol=1e-8, atol=1e-12, equal_nan=True
            )
        assert pou.rho_ == tps.rho_
        Xq = np.random.default_rng(5).uniform(size=(30, 2))
        assert_allclose(pou.predict(Xq), tps.predict(Xq), rtol=1e-8, atol=1e-10)


# ------------------------------------------------------- naive references
def _patches_of(est, X):
    """Members (within the support, farthest included) and raw weights of each patch."""
    out = []
    for c, r in zip(est.patch_centers_, est.patch_radii_, strict=True):
        d2 = ((X - c) ** 2).sum(axis=1)
        members = np.flatnonzero(d2 <= r * r * (1 + 1e-12))
        out.append((members, patch_weight(d2[members] / (r * r))))
    return out


def _naive_blend(X, y, w, patches, rho, leave_out=None, base=None):
    """The blended smoother by its definition: patch splines refitted, blended.

    ``leave_out`` (bool mask) drops samples from every patch fit; ``base``
    (the per-patch predictions of a fit without ``leave_out``) lets patches
    that hold none of the left-out samples be reused, as they are unchanged.
    Returns the blend and the per-patch predictions.
    """
    rows = np.concatenate([m for m, _ in patches])
    W, total = normalize_weights(rows, np.concatenate([v for _, v in patches]), X.shape[0])
    assert np.all(total > 0)
    out = np.zeros((X.shape[0],) + y.shape[1:])
    preds = []
    start = 0
    for p, (m, _) in enumerate(patches):
        if base is not None and not leave_out[m].any():
            pred = base[p]
        else:
            keep = m if leave_out is None else m[~leave_out[m]]
            est = ThinPlateSplineRegressor(rho).fit(X[keep], y[keep], sample_weight=w[keep])
            pred = est.predict(X[m])
        preds.append(pred)
        Wp = W[start : start + m.size]
        out[m] += Wp.reshape((-1,) + (1,) * (y.ndim - 1)) * pred
        start += m.size
    return out, preds


def _naive_hat(X, w, patches, rho):
    """The blended smoother's hat matrix: column ``j`` its response to the unit vector ``e_j``.

    Each patch's spline is fitted once to the unit vectors of its members as
    targets (one multi-output fit: each column fitted on its own); a patch
    holding no ``j`` sees zero data, whose spline is zero. The first column
    is checked against refitting every patch to ``e_0``.
    """
    G = X.shape[0]
    rows = np.concatenate([m for m, _ in patches])
    W, _ = normalize_weights(rows, np.concatenate([v for _, v in patches]), G)
    H = np.zeros((G, G))
    start = 0
    for m, _ in patches:
        est = ThinPlateSplineRegressor(rho).fit(X[m], np.eye(m.size), sample_weight=w[m])
        H[np.ix_(m, m)] += W[start : start + m.size, None] * est.predict(X[m])
        start += m.size
    assert_allclose(H[:, 0], _naive_blend(X, np.eye(G)[0], w, patches, rho)[0], atol=1e-14)
    return H


@pytest.mark.parametrize("weighted", [False, True])
def test_blended_criteria_equal_naive_refits(weighted):
    X, y = _surface(45, seed=6)
    X = np.vstack([X, X[:3]])  # duplicate sites: left out with all their copies
    y = np.concatenate([y, y[:3] - 0.05])
    N = X.shape[0]
    w = np.random.default_rng(7).uniform(0.5, 2.0, N) if weighted else np.ones(N)
    rhos = np.array([1e-4, 1e-1])
    cv = PartitionOfUnityTPSCV(rhos, patch_size=12, overlap=2.0, n_select=None, loss="absolute")
    cv.fit(X, y, sample_weight=w)
    assert cv.n_patches_ > 5
    # The default loss is squared (as ThinPlateSplineCV's).
    sq = PartitionOfUnityTPSCV(rhos, patch_size=12, overlap=2.0, n_select=None)
    sq.fit(X, y, sample_weight=w)
    patches = _patches_of(cv, X)
    sites = np.unique(X, axis=0, return_inverse=True)[1].reshape(-1)
    Xu, inv = np.unique(X, axis=0, return_inverse=True)
    G = Xu.shape[0]
    wu = np.bincount(inv.reshape(-1), weights=w, minlength=G)
    pu = _patches_of(cv, Xu)
    for r, rho in enumerate(rhos):
        fit, base = _naive_blend(X, y, w, patches, rho)
        loo = np.array(
            [
                _naive_blend(X, y, w, patches, rho, leave_out=sites == sites[i], base=base)[0][i]
                for i in range(N)
            ]
        )
        assert_allclose(cv.cv_results_["training_error"][r], np.abs(y - fit).mean(), rtol=1e-7)
        assert_allclose(cv.cv_results_["loo_error"][r], np.abs(y - loo).mean(), rtol=1e-7)
        assert_allclose(sq.cv_results_["training_error"][r], np.mean((y - fit) ** 2), rtol=1e-7)
        assert_allclose(sq.cv_results_["loo_error"][r], np.mean((y - loo) ** 2), rtol=1e-7)
        # The hat matrix of the blended smoother on the distinct sites.
        H = _naive_hat(Xu, wu, pu, rho)
        assert_allclose(cv.cv_results_["effective_dof"][r], np.trace(H), rtol=1e-7)
        gcv = N * np.sum(w * (y - fit) ** 2) / (N - np.trace(H)) ** 2
        assert_allclose(cv.cv_results_["gcv"][r], gcv, rtol=1e-7)


def test_regressor_predicts_the_naive_blend():
    X, y = _surface(90, t=2, seed=8)
    reg = PartitionOfUnityTPSRegressor(1e-3, patch_size=20, overlap=2.5).fit(X, y)
    patches = _patches_of(reg, X)
    naive = _naive_blend(X, y, np.ones(90), patches, 1e-3)[0]
    assert_allclose(reg.predict(X), naive, rtol=1e-8, atol=1e-12)


def test_cv_equals_regressor_at_the_chosen_rho():
    X, y = _surface(400, seed=9)
    for n_select in (None, 100):
        cv = PartitionOfUnityTPSCV(patch_size=30, n_select=n_select).fit(X, y)
        reg = PartitionOfUnityTPSRegressor(cv.rho_, patch_size=30).fit(X, y)
        Xq = np.random.default_rng(1).uniform(size=(100, 2))
        assert_allclose(cv.predict(Xq), reg.predict(Xq), rtol=1e-9, atol=1e-12)


def test_subset_criteria_cover_their_points_completely():
    X, _ = _surface(3000, seed=10)
    cover = build_cover(X, 40, 3.0)
    W, _ = normalize_weights(cover.members, cover.weights, 3000)
    sub = evaluation_subset(cover, W, 500)
    assert 400 <= sub.locations.size <= 900
    need = np.zeros(cover.members.shape[0], dtype=bool)
    need[sub.patches] = True
    touching = np.isin(cover.members, sub.locations) & (W > 0)
    assert np.all(need[touching.any(axis=1)])  # every weighing patch is evaluated
    assert sub.patches.size < 0.5 * cover.members.shape[0]
    cv = PartitionOfUnityTPSCV(patch_size=40, overlap=3.0, n_select=500).fit(X, np.sin(X[:, 0]))
    assert cv.n_select_ == sub.locations.size


def test_choice_resolved_paired_standard_errors():
    from skrbf._pou import SELECT_SPAN, SELECT_Z, choice_resolved

    rng = np.random.default_rng(40)
    near = 1e-2 * SELECT_SPAN / 2  # within SELECT_SPAN of the choice 1e-2
    rhos = np.array([0.0, 1e-3, 1e-2, near, 1.0])
    base = rng.uniform(size=(500, 1))  # shared by every rho: the paired test removes it
    terms = base + 0.05 * rng.standard_normal((500, 5)) + np.array([1.0, 1.0, 0.0, 0.0, 0.0])
    d = terms[:, 4] - terms[:, 2]
    se = d.std(ddof=1) / np.sqrt(d.size)
    # The rival at rho = 1 (100 times away): its mean paired difference just
    # above / below SELECT_Z standard errors; the one at `near` never counts.
    for k, expected in ((1.2, True), (0.8, False)):
        t = terms.copy()
        t[:, 4] += k * SELECT_Z * se - d.mean()
        t[:, 3] = t[:, 2]
        assert choice_resolved(t, rhos, 2) is expected
    # Non-finite columns (GCV at rho = 0) are no rivals; at rho = 0 every positive rho is far.
    t = terms.copy()
    t[:, 4] += 1.0
    t[:, 0] = np.nan
    assert choice_resolved(t, rhos, 2)
    assert not choice_resolved(base + 0.05 * rng.standard_normal((500, 5)), rhos, 0)
    assert choice_resolved(terms[:1], rhos, 2)  # one sample: no standard error


def test_auto_n_select_doubles_while_unresolved(monkeypatch):
    X, y = _surface(4000, seed=41, noise=0.1)
    monkeypatch.setattr(_pou, "SELECT_START", 200)
    monkeypatch.setattr(_pou, "SELECT_MAX", 800)
    fits = {
        n: PartitionOfUnityTPSCV(patch_size=40, n_select=n, rho_selection="global").fit(X, y)
        for n in (200, 400, 800)
    }

    def same(a, b):  # the same last evaluation (its points and curves)
        assert a.n_select_ == b.n_select_
        for column in ("gcv", "training_error", "effective_dof"):
            assert_array_equal(a.cv_results_[column], b.cv_results_[column])

    def pooled(a, calls, b):
        # The choice: the lowest mean of the per-point terms of every evaluation
        # so far (each distinct sample once, the last evaluation's rows last).
        terms = calls[-1].args[0]
        assert terms.shape[0] > b.n_select_ or len(calls) == 1
        assert_allclose(terms[-b.n_select_ :].mean(axis=0), b.cv_results_["loo_error"])
        assert a.rho_ == a.rhos_[int(np.argmin(terms.mean(axis=0)))]
        # cv_results_ shows the criterion of the choice: the pooled mean, rank 1 at best
        assert_allclose(a.cv_results_["loo_error"], terms.mean(axis=0), rtol=1e-12)
        assert a.cv_results_["rank_loo_error"][a.best_index_] == 1
        assert a.best_error_ == a.cv_results_["loo_error"][a.best_index_]
        reg = PartitionOfUnityTPSRegressor(rho=a.rho_, patch_size=40).fit(X, y)
        assert_allclose(a.predict(X[:50]), reg.predict(X[:50]), rtol=1e-8, atol=1e-10)

    # Never resolved: doubled up to SELECT_MAX; always resolved: the first subset.
    with mock.patch("skrbf._pou.choice_resolved", return_value=False) as never:
        auto = PartitionOfUnityTPSCV(patch_size=40).fit(X, y)
    same(auto, fits[800])
    assert never.call_count == 3
    pooled(auto, never.call_args_list, fits[800])
    with mock.patch("skrbf._pou.choice_resolved", return_value=True) as always:
        auto = PartitionOfUnityTPSCV(patch_size=40).fit(X, y)
    same(auto, fits[200])
    assert always.call_count == 1
    assert auto.rho_ == fits[200].rho_  # one evaluation: nothing pooled
    assert_array_equal(auto.predict(X[:50]), fits[200].predict(X[:50]))
    # As decided: the first subset (in the order 200, 400, 800) whose choice is resolved.
    with mock.patch("skrbf._pou.choice_resolved", wraps=_pou.choice_resolved) as test:
        auto = PartitionOfUnityTPSCV(patch_size=40).fit(X, y)
    decisions = [c.args for c in test.call_args_list]
    verdicts = [_pou.choice_resolved(*a) for a in decisions]
    assert all(not v for v in verdicts[:-1])
    same(auto, fits[[200, 400, 800][len(verdicts) - 1]])
    pooled(auto, test.call_args_list, fits[[200, 400, 800][len(verdicts) - 1]])
    # The terms are the blended leave-one-out losses at the evaluated samples.
    first = decisions[0]
    assert first[0].shape == (fits[200].n_select_, fits[200].rhos_.size)
    assert_allclose(first[0].mean(axis=0), fits[200].cv_results_["loo_error"], rtol=1e-10)
    # Every point (no subset): nothing to resolve.
    with mock.patch("skrbf._pou.choice_resolved") as none:
        PartitionOfUnityTPSCV(patch_size=40, n_select=None).fit(X, y)
    assert none.call_count == 0


def test_auto_n_select_grows_on_a_flat_criterion_only(monkeypatch):
    # Smooth and noisy: the criterion is flat over many rhos, the subset grows;
    # fine detail and little noise: a sharp minimum, the first subset stays.
    monkeypatch.setattr(_pou, "SELECT_START", 300)
    rng = np.random.default_rng(42)
    X = rng.uniform(size=(6000, 2))
    smooth = X[:, 0] + 0.5 * X[:, 1] ** 2 + 0.2 * rng.standard_normal(6000)
    detail = np.sin(30 * X[:, 0]) * np.cos(30 * X[:, 1]) + 0.01 * rng.standard_normal(6000)
    first = PartitionOfUnityTPSCV(patch_size=40, n_select=300)
    assert PartitionOfUnityTPSCV(patch_size=40).fit(X, smooth).n_select_ > (
        first.fit(X, smooth).n_select_
    )
    assert PartitionOfUnityTPSCV(patch_size=40).fit(X, detail).n_select_ == (
        first.fit(X, detail).n_select_
    )
    # GCV has its own terms (squared residuals over (1 - dof / n)**2).
    gcv = PartitionOfUnityTPSCV(patch_size=40, criterion="gcv", n_select=300).fit(X, detail)
    with mock.patch("skrbf._pou.choice_resolved", wraps=_pou.choice_resolved) as test:
        auto = PartitionOfUnityTPSCV(patch_size=40, criterion="gcv").fit(X, detail)
    terms = test.call_args_list[0].args[0]
    ratio = terms.mean(axis=0)[1:] / gcv.cv_results_["gcv"][1:]
    assert_allclose(ratio, ratio[0], rtol=1e-10)  # the mean is GCV up to one factor
    assert auto.n_select_ >= gcv.n_select_


def test_subset_is_many_short_runs_spread_over_the_tree_order():
    X, _ = _surface(20_000, seed=12)
    cover = build_cover(X, 100, 2.5)
    W, _ = normalize_weights(cover.members, cover.weights, X.shape[0])
    sub = evaluation_subset(cover, W, 2500)
    cell_of = np.empty(X.shape[0], dtype=int)
    for j, c in enumerate(cover.cells):
        cell_of[c] = j
    chosen = np.unique(cell_of[sub.locations])
    runs, counts = np.unique(chosen // EVAL_RUN_CELLS, return_counts=True)
    assert np.all(counts == EVAL_RUN_CELLS)  # whole runs of cells
    assert np.all(np.isin(np.flatnonzero(np.isin(cell_of, chosen)), sub.locations))
    per_run = X.shape[0] * EVAL_RUN_CELLS / len(cover.cells)
    assert runs.size == int(np.ceil(2500 / per_run))  # the fewest runs that hold 2500
    n_runs = len(cover.cells) // EVAL_RUN_CELLS
    gaps = np.diff(np.concatenate([[-1], runs, [n_runs]]))
    assert gaps.max() <= 2 * n_runs / runs.size  # spread over the whole order


# --------------------------------------------------------------- geometry
def test_every_training_point_is_covered_with_margin():
    rng = np.random.default_rng(11)
    # Clusters of very different density and an isolated point.
    X = np.vstack([rng.normal(0, 0.01, (500, 2)), rng.uniform(-1, 1, (300, 2)), [[5.0, 5.0]]])
    cover = build_cover(X, 25, 2.0)
    q2 = np.full(X.shape[0], np.inf)
    d2 = ((X[cover.members] - cover.centers[:, None]) ** 2).sum(-1) / cover.radii[:, None] ** 2
    np.minimum.at(q2, cover.members.ravel(), d2.ravel())
    assert np.all(q2 <= COVER_Q2)
    assert np.all(cover.members.shape[1] == 25)
    # every location inside a support is a member of that patch
    for c, r, m in zip(cover.centers, cover.radii, cover.members, strict=True):
        inside = np.flatnonzero(((X - c) ** 2).sum(1) < r * r)
        assert set(inside) <= set(m)


@pytest.mark.parametrize("weight", ["quartic", "wendland"])
def test_surface_is_continuous_across_patch_rims_and_outside(weight):
    X, y = _surface(600, seed=12)
    reg = PartitionOfUnityTPSRegressor(1e-4, patch_size=30, weight=weight).fit(X, y)
    rng = np.random.default_rng(13)
    eps = 1e-9
    for p in rng.choice(reg.n_patches_, 20, replace=False):
        u = rng.standard_normal(2)
        u /= np.linalg.norm(u)
        x0 = reg.patch_centers_[p] + reg.patch_radii_[p] * u
        f = reg.predict(np.stack([x0 - eps * u, x0, x0 + eps * u]))
        assert np.abs(np.diff(f)).max() < 1e-6
    # A line from the middle to far outside the data (dilated weights there).
    s = np.linspace(0.0, 3.0, 30001)[:, None]
    line = np.array([0.5, 0.5]) + s * np.array([0.8, 0.6])
    f = reg.predict(line)
    assert np.all(np.isfinite(f))
    steps = np.abs(np.diff(f))
    coarse = np.abs(np.diff(f[::10]))
    assert steps.max() < 0.2 * coarse.max()  # increments shrink with the step: no jumps


def test_query_weights_match_training_weights():
    X, _ = _surface(500, seed=14)
    cover = build_cover(X, 30, 3.0)
    patch, query, w = query_weights(cover.centers, cover.radii, X)
    ref = {}
    for p in range(cover.members.shape[0]):
        for j, v in zip(cover.members[p], cover.weights[p], strict=True):
            if v > 0:
                ref[(int(j), p)] = v
    got = {(int(q), int(p)): v for p, q, v in zip(patch, query, w, strict=True)}
    assert got.keys() == ref.keys()
    assert_allclose([got[k] for k in ref], list(ref.values()), rtol=1e-12)


def test_interpolates_at_rho_zero():
    X, y = _surface(500, seed=15)
    reg = PartitionOfUnityTPSRegressor(0.0, patch_size=40).fit(X, y)
    assert_allclose(reg.predict(X), y, atol=1e-8)


@pytest.mark.parametrize("d", [1, 3])
def test_one_and_three_dimensions(d):
    X, y = _surface(1500 if d == 3 else 400, d=d, seed=16, noise=0.02)
    cv = PartitionOfUnityTPSCV(patch_size=40, overlap=3.0).fit(X, y)
    Xt, yt = _surface(200, d=d, seed=17, noise=0.0)
    mid = np.all((Xt > 0.1) & (Xt < 0.9), axis=1)
    assert np.sqrt(np.mean((cv.predict(Xt[mid]) - yt[mid]) ** 2)) < 0.03


def test_multi_output_equals_columns():
    X, y = _surface(500, t=2, seed=18)
    both = PartitionOfUnityTPSRegressor(1e-3, patch_size=30).fit(X, y)
    Xq = np.random.default_rng(0).uniform(size=(40, 2))
    for j in range(2):
        one = PartitionOfUnityTPSRegressor(1e-3, patch_size=30).fit(X, y[:, j])
        assert_allclose(both.predict(Xq)[:, j], one.predict(Xq), rtol=1e-8, atol=1e-11)


def test_integer_weights_equal_repeated_rows():
    X, y = _surface(300, seed=19)
    k = np.random.default_rng(1).integers(1, 4, 300)
    a = PartitionOfUnityTPSRegressor(1e-3, patch_size=30).fit(X, y, sample_weight=k)
    b = PartitionOfUnityTPSRegressor(1e-3, patch_size=30).fit(np.repeat(X, k, 0), np.repeat(y, k))
    Xq = np.random.default_rng(2).uniform(size=(30, 2))
    assert_allclose(a.predict(Xq), b.predict(Xq), rtol=1e-9, atol=1e-12)
    rhos = [1e-4, 1e-2]
    c = PartitionOfUnityTPSCV(rhos, patch_size=30).fit(X, y, sample_weight=k)
    d = PartitionOfUnityTPSCV(rhos, patch_size=30).fit(np.repeat(X, k, 0), np.repeat(y, k))
    # The hat trace is over the distinct sites (sample-based means differ by design).
    assert_allclose(c.cv_results_["effective_dof"], d.cv_results_["effective_dof"], rtol=1e-9)


# ----------------------------------------------------------- determinism
def test_identical_for_every_n_jobs():
    X, y = _surface(3000, seed=20)
    Xq = np.random.default_rng(3).uniform(size=(200, 2))
    a = PartitionOfUnityTPSCV(patch_size=30, n_jobs=1).fit(X, y)
    b = PartitionOfUnityTPSCV(patch_size=30, n_jobs=2).fit(X, y)
    assert a.rho_ == b.rho_
    assert_array_equal(a.cv_results_["loo_error"], b.cv_results_["loo_error"])
    assert_array_equal(a.predict(Xq), b.predict(Xq))
    c = PartitionOfUnityTPSCV(patch_size=30).fit(X[::-1][::-1].copy(), y)
    assert_array_equal(a.predict(Xq), c.predict(Xq))
    # One joblib worker: the blocks run on skrbf's own threads (three here,
    # whatever the machine); one thread under a threadpoolctl limit of 1.
    with (
        mock.patch("skrbf._pou.default_n_threads", return_value=3),
        mock.patch("skrbf._pou.ordered_map", wraps=_pou.ordered_map) as threads,
    ):
        t = PartitionOfUnityTPSCV(patch_size=30).fit(X, y)
        assert threads.call_count > 0
        assert {c.args[2] for c in threads.call_args_list} == {3}
        threads.reset_mock()
        with joblib.parallel_config(n_jobs=2):  # the config's joblib workers run them
            u = PartitionOfUnityTPSCV(patch_size=30).fit(X, y)
        assert threads.call_count == 0
    with threadpoolctl.threadpool_limits(1):
        assert default_n_threads() == 1
        s = PartitionOfUnityTPSCV(patch_size=30).fit(X, y)
    for other in (t, s, u):
        assert other.rho_ == a.rho_
        assert_array_equal(a.cv_results_["loo_error"], other.cv_results_["loo_error"])
        assert_array_equal(a.predict(Xq), other.predict(Xq))


def test_per_patch_rhos():
    rng = np.random.default_rng(21)
    X = rng.uniform(size=(2000, 2))
    noise = np.where(X[:, 0] < 0.5, 0.01, 0.3)  # two noise levels
    y = np.sin(6 * X[:, 1]) + noise * rng.standard_normal(2000)
    cv = PartitionOfUnityTPSCV(patch_size=40, rho_selection="per_patch").fit(X, y)
    left = cv.patch_centers_[:, 0] < 0.4
    right = cv.patch_centers_[:, 0] > 0.6
    assert np.median(cv.patch_rhos_[right]) > 10 * np.median(cv.patch_rhos_[left])
    assert np.isfinite(cv.best_error_)
    # one patch: per-patch and global choose the same
    Xs, ys = _surface(60, seed=22)
    g = PartitionOfUnityTPSCV(patch_size=100).fit(Xs, ys)
    p = PartitionOfUnityTPSCV(patch_size=100, rho_selection="per_patch").fit(Xs, ys)
    assert p.rho_ == g.rho_
    assert_allclose(p.best_error_, g.best_error_, rtol=1e-12)


# -------------------------------------------------------------- bad input
def test_bad_input_messages():
    X, y = _surface(200, seed=23)
    with pytest.raises(ValueError, match="patch_size=3 is too small"):
        PartitionOfUnityTPSRegressor(patch_size=3).fit(X, y)
    with pytest.raises(ValueError, match="overlap"):
        PartitionOfUnityTPSRegressor(overlap=0.5).fit(X, y)
    with pytest.raises(ValueError, match="weight"):
        PartitionOfUnityTPSRegressor(weight="gauss").fit(X, y)
    with pytest.raises(ValueError, match="patch_size"):
        PartitionOfUnityTPSRegressor(patch_size=True).fit(X, y)
    with pytest.raises(ValueError, match="NaN"):
        PartitionOfUnityTPSRegressor().fit(np.where(X > 0.99, np.nan, X), y)
    with pytest.raises(ValueError, match="rhos must be"):
        PartitionOfUnityTPSCV(rhos=[-1.0, 1.0]).fit(X, y)
    with pytest.raises(ValueError, match="undefined on every candidate"):
        PartitionOfUnityTPSCV(rhos=[0.0], criterion="gcv").fit(X, y)
    # A patch of collinear points (a line of data beside a cloud).
    line = np.column_stack([np.linspace(5, 6, 100), np.full(100, 5.0)])
    Xl = np.vstack([X, line])
    with pytest.raises(ValueError, match="points of patch .* do not determine a polynomial"):
        PartitionOfUnityTPSRegressor(patch_size=20).fit(Xl, np.zeros(300))
    reg = PartitionOfUnityTPSRegressor(patch_size=20).fit(X, y)
    with pytest.raises(ValueError, match="features"):
        reg.predict(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="cannot be represented"):
        reg.predict([[1e300, 0.0]])
    with pytest.raises(ValueError, match="cannot be represented"):
        reg.predict([[1e152, 0.0]])  # within the global limit, beyond the patches'
    assert np.all(np.isfinite(reg.predict([[1e100, -1e100]])))


@pytest.mark.parametrize("factor", [1e200, 1e-200])
def test_target_magnitude_for_the_squaring_criteria(factor):
    X, y = _surface(600, seed=43)
    kw = {"patch_size": 60, "rhos": np.geomspace(1e-5, 1e-1, 5)}
    for extra in ({}, {"criterion": "gcv"}, {"criterion": "gcv", "loss": "absolute"}):
        with pytest.raises(ValueError, match=r"The largest \|y\| is"):
            PartitionOfUnityTPSCV(**kw, **extra).fit(X, y * factor)
    # The absolute leave-one-out error is scale-free: the same choice at any scale.
    ref = PartitionOfUnityTPSCV(**kw, loss="absolute").fit(X, y)
    big = PartitionOfUnityTPSCV(**kw, loss="absolute").fit(X, y * factor)
    assert big.rho_ == ref.rho_
    assert_allclose(big.predict(X[:20]), factor * ref.predict(X[:20]), rtol=1e-9)
    assert_allclose(big.cv_results_["loo_error"], factor * ref.cv_results_["loo_error"], rtol=1e-9)


def test_near_duplicates_warn_not_nan():
    X, y = _surface(300, seed=24)
    X = np.vstack([X, X[:20] + 1e-13])
    y = np.concatenate([y, y[:20] + 0.3])
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        reg = PartitionOfUnityTPSRegressor(0.0, patch_size=30).fit(
            X, y, sample_weight=np.ones(320) * 2
        )
    assert any("patch systems are" in str(r.message) for r in rec)
    assert np.all(np.isfinite(reg.predict(X)))


def test_patch_size_candidates():
    X, y = _surface(300, seed=25)
    rhos = np.geomspace(1e-5, 1e-1, 6)
    both = PartitionOfUnityTPSCV(rhos, patch_size=[1000, 25], n_select=None).fit(X, y)
    small = PartitionOfUnityTPSCV(rhos, patch_size=25).fit(X, y)
    exact = ThinPlateSplineCV(rhos, criterion="loo").fit(X, y)  # the same (default) loss
    res = both.cv_results_
    assert list(res["param_patch_size"]) == [25] * 6 + [1000] * 6
    assert_allclose(res["loo_error"][:6], small.cv_results_["loo_error"], rtol=1e-12)
    assert_allclose(res["loo_error"][6:], exact.cv_results_["loo_error"], rtol=1e-8)
    assert both.best_index_ == int(np.argmin(res["loo_error"]))
    assert both.patch_size_ == res["params"][both.best_index_]["patch_size"]
    assert both.best_error_ == res["loo_error"][both.best_index_]
    # any array-like of candidates: a tuple or an ndarray is the list (an
    # ndarray raised numpy's "truth value of an array is ambiguous")
    for sizes in [(1000, 25), np.array([1000, 25]), np.array([25, 1000], dtype=np.int32)]:
        other = PartitionOfUnityTPSCV(rhos, patch_size=sizes, n_select=None).fit(X, y)
        assert other.patch_size_ == both.patch_size_ and other.rho_ == both.rho_
        for col in ["param_patch_size", "param_rho", "loo_error", "gcv", "effective_dof"]:
            assert_array_equal(other.cv_results_[col], res[col])
        assert_array_equal(other.predict(X), both.predict(X))
    assert_array_equal(
        PartitionOfUnityTPSCV(rhos, patch_size=np.array(25)).fit(X, y).predict(X),
        small.predict(X),
    )
    for bad in [[], np.array([]), np.array([[25, 50]]), np.array([25.0, 50.0]), [True, 50]]:
        with pytest.raises(ValueError, match='patch_size must be "auto", an int >= 2 or a non-'):
            PartitionOfUnityTPSCV(patch_size=bad).fit(X, y)
    with pytest.raises(ValueError, match="patch_size=2 is too small"):
        PartitionOfUnityTPSCV(patch_size=[2, 50]).fit(X, y)


@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("weighted", [False, True])
def test_patch_solve_equals_the_eigen_path(degree, weighted):
    from skrbf._core._patches import patch_fits, patch_solve

    rng = np.random.default_rng(30)
    P, n = 37, 25  # more than one block of SOLVE_BLOCK patches
    Xl = rng.uniform(-1, 1, size=(P, n, 2))
    y = rng.standard_normal((P, n, 2))
    d = np.sqrt(rng.uniform(0.5, 3.0, size=(P, n))) if weighted else None
    rho = 10.0 ** rng.uniform(-4, 0, P)
    coef, poly = patch_solve(Xl, y, d, rho, degree)
    ref = patch_fits(Xl, y, d, rho, degree)
    assert_allclose(coef, ref.coef, rtol=1e-8, atol=1e-8 * np.abs(ref.coef).max())
    assert_allclose(poly, ref.poly_coef, rtol=1e-8, atol=1e-8 * np.abs(ref.poly_coef).max())


def test_auto_patch_size_follows_the_dof_rule(monkeypatch):
    from skrbf import _pou

    # Smaller sizes than the defaults (100 to 1000), for speed; same rule.
    monkeypatch.setattr(_pou, "AUTO_START", 30)
    monkeypatch.setattr(_pou, "AUTO_MAX", 120)
    AUTO_START, AUTO_PATCH_DOF, _grown_size = 30, _pou.AUTO_PATCH_DOF, _pou._grown_size
    rng = np.random.default_rng(31)
    X = rng.uniform(size=(3000, 2))
    smooth = X[:, 0] + np.sin(2 * X[:, 1])
    # Smooth and noisy: few dof per patch of 30, so a larger size is tried.
    y = smooth + 0.1 * rng.standard_normal(3000)
    cv = PartitionOfUnityTPSCV(n_select=1500).fit(X, y)
    res = cv.cv_results_
    sizes = list(dict.fromkeys(int(s) for s in res["param_patch_size"]))
    assert sizes[0] == AUTO_START and len(sizes) >= 2
    first = res["param_patch_size"] == AUTO_START
    i = int(np.argmin(res["loo_error"][first]))
    dof = res["effective_dof"][first][i]
    assert AUTO_START * dof / cv.n_select_ < AUTO_PATCH_DOF
    assert [sizes[1]] == _grown_size(AUTO_START, dof / cv.n_select_, 3000, 1)
    assert cv.best_index_ == int(np.argmin(res["loo_error"]))
    assert cv.patch_size_ == res["params"][cv.best_index_]["patch_size"]
    # The same as the list of those sizes given explicitly.
    listed = PartitionOfUnityTPSCV(patch_size=sizes, n_select=1500).fit(X, y)
    assert listed.best_index_ == cv.best_index_
    assert_array_equal(listed.cv_results_["loo_error"], res["loo_error"])
    assert_array_equal(listed.predict(X[:50]), cv.predict(X[:50]))
    # Fine detail, little noise: many dof per patch, so the first size stays.
    detail = np.sin(40 * X[:, 0]) * np.cos(40 * X[:, 1]) + 0.01 * rng.standard_normal(3000)
    cv = PartitionOfUnityTPSCV(n_select=1500).fit(X, detail)
    assert set(int(s) for s in cv.cv_results_["param_patch_size"]) == {AUTO_START}
    # Fewer distinct points than the first size: one patch, the exact spline.
    Xs, ys = _surface(25, seed=32)
    one = PartitionOfUnityTPSCV(rhos=[0.0, 1e-3, 1e-1]).fit(Xs, ys)
    tps = ThinPlateSplineCV(rhos=[0.0, 1e-3, 1e-1], criterion="loo").fit(Xs, ys)
    assert one.n_patches_ == 1 and one.rho_ == tps.rho_


def test_auto_growth_and_budget():
    from skrbf._pou import AUTO_START, AUTO_STEPS, _grown_size, auto_cap

    # the budget: 100-point patches at 10**5 locations and beyond, larger below
    assert auto_cap(10**5) == auto_cap(10**7) == AUTO_START == 100
    assert auto_cap(2000) == 707 and auto_cap(500) == 1000
    # the first step is the dof rule alone (no growth if it asks for < 25% more)
    assert _grown_size(100, 30 / 110, 2000, 1) == []
    assert _grown_size(100, 0.1, 2000, 1) == [300]
    # after a grown size improved the criterion: at least 1.6 times larger
    assert _grown_size(242, 0.1058, 2000, 2) == [388]
    assert _grown_size(300, 0.01, 2000, 2) == [707]  # capped by the budget
    assert _grown_size(621, 0.08, 2000, 4) == []  # the cap is < 25% larger
    assert _grown_size(300, 0.05, 500, 2) == [500]  # every location: the exact spline
    assert _grown_size(300, 0.05, 5000, AUTO_STEPS) == []


@pytest.mark.parametrize("span", [1e200, 1e-200])
def test_cv_default_grid_not_representable_is_a_clear_error(span):
    # the pooled patch spectra in the units of X overflow (or underflow):
    # the error names the span, as ThinPlateSplineCV's does
    X, y = _surface(600, seed=4)
    with pytest.raises(ValueError, match="default rho grid .* rescale X, or pass rhos"):
        PartitionOfUnityTPSCV(patch_size=30).fit(X * span, y)


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("rho_selection", ["global", "per_patch"])
def test_cv_default_grid_scales_with_a_uniform_weight_scale(weighted, rho_selection):
    # As ThinPlateSplineCV's: the grid comes from the weighted spectra, so
    # weights c * w give the grid and the chosen rhos times c and the same
    # surface (the unit-weight spectra gave rho_ 0.051 at every scale).
    X, y = _surface(800, seed=2)
    w = np.random.default_rng(3).uniform(0.5, 2.0, 800) if weighted else np.ones(800)
    kw = dict(patch_size=[60, 120], rho_selection=rho_selection)
    ref = PartitionOfUnityTPSCV(**kw).fit(X, y, sample_weight=w)
    for c in [1e-12, 1.0, 1e4]:
        cv = PartitionOfUnityTPSCV(**kw).fit(X, y, sample_weight=c * w)
        assert cv.patch_size_ == ref.patch_size_ and cv.best_index_ == ref.best_index_
        assert_allclose(cv.rhos_, c * ref.rhos_, rtol=1e-10)
        assert_allclose(cv.patch_rhos_, c * ref.patch_rhos_, rtol=1e-10)
        assert_allclose(cv.rho_, c * ref.rho_, rtol=1e-10)
        assert_allclose(cv.predict(X), ref.predict(X), rtol=0, atol=1e-12)


def test_memory_budget_names_patch_size(monkeypatch):
    # One patch of every point is the exact spline: the budget of
    # ThinPlateSplineRegressor's, before anything is allocated (it fitted,
    # with a 422 MiB peak, under a 50M budget).
    monkeypatch.setenv("SKRBF_MEMORY_LIMIT", "50M")
    X, y = _surface(3000, seed=6)
    with pytest.raises(ValueError, match="3000 distinct points needs"):
        ThinPlateSplineRegressor().fit(X, y)
    one = r" \(one patch of all 3000 distinct points: the exact spline\) needs "
    with pytest.raises(ValueError, match="3000" + one + r"343\.4 MiB .*use a smaller patch_size"):
        PartitionOfUnityTPSRegressor(patch_size=3000).fit(X, y)
    with pytest.raises(ValueError, match="5000" + one + r"137\.4 MiB"):  # rho > 0: Cholesky
        PartitionOfUnityTPSRegressor(1e-3, patch_size=5000).fit(X, y)
    with pytest.raises(ValueError, match="3000" + one + r"345\.4 MiB"):  # 30 rhos' paths
        PartitionOfUnityTPSCV(patch_size=[100, 3000]).fit(X, y)
    monkeypatch.setenv("SKRBF_MEMORY_LIMIT", "none")
    PartitionOfUnityTPSRegressor(patch_size=3000).fit(X[:400], y[:400])


def test_auto_patch_size_grows_within_the_memory_budget(monkeypatch):
    # "auto" does not try a grown size beyond the budget (here 917 points:
    # 32.7 MiB a patch; the first size's blocks of 52 patches of 100, 23.5
    # MiB, fit): the fit of the sizes within it. One thread: one block at once.
    X, y = _surface(1000, seed=5, noise=0.2)
    with threadpoolctl.threadpool_limits(1):
        free = PartitionOfUnityTPSCV().fit(X, y)
        sizes = free.cv_results_["param_patch_size"]
        assert list(dict.fromkeys(sizes)) == [100, 917]
        monkeypatch.setenv("SKRBF_MEMORY_LIMIT", "30M")
        capped = PartitionOfUnityTPSCV().fit(X, y)
        big = r"patch_size=917 \(3 patches of 917 .* at once\) needs 32\.7 MiB"
        with pytest.raises(ValueError, match=big):
            PartitionOfUnityTPSCV(patch_size=[100, 917]).fit(X, y)
    first = sizes == 100
    assert list(capped.cv_results_["param_patch_size"]) == list(sizes[first])
    assert_array_equal(capped.cv_results_["loo_error"], free.cv_results_["loo_error"][first])
    assert capped.patch_size_ == free.patch_size_ == 100
    assert_array_equal(capped.predict(X), free.predict(X))


def test_auto_patch_size_grows_past_survey_lines():
    # 8 lines 1 apart, 120 points 0.01 apart along each: 100 (and fewer)
    # nearest points lie on one line. A given size says what to do; "auto"
    # grows its first size (100 -> 160, AUTO_GROWTH) until every patch
    # determines the polynomial (it raised "Increase patch_size").
    L, n = 8, 120
    X = np.column_stack([np.tile(np.arange(n) * 0.01, L), np.repeat(np.arange(L) * 1.0, n)])
    y = np.sin(2 * X[:, 0]) + np.cos(0.5 * X[:, 1])
    y = y + 0.05 * np.random.default_rng(7).standard_normal(y.size)
    with pytest.raises(ValueError, match=r'100 points .* line.*patch_size="auto"\), which grows'):
        PartitionOfUnityTPSRegressor(patch_size=100).fit(X, y)
    cv = PartitionOfUnityTPSCV().fit(X, y)
    sizes = cv.cv_results_["param_patch_size"]
    assert sizes[0] == 160 and cv.patch_size_ >= 160
    first = PartitionOfUnityTPSCV(patch_size=160).fit(X, y)
    for col in ["param_rho", "loo_error", "gcv", "effective_dof"]:
        assert_array_equal(cv.cv_results_[col][sizes == 160], first.cv_results_[col])


# ------------------------------------- evidence-based choices (paired tests)
def test_significantly_lower_is_a_paired_z_test():
    from skrbf._pou import SELECT_Z, significantly_lower

    rng = np.random.default_rng(50)
    ref = rng.uniform(size=400)
    diff = 0.01 + 0.1 * rng.standard_normal(400)
    z = diff.mean() / (diff.std(ddof=1) / np.sqrt(400))
    assert significantly_lower(ref - diff, ref) == (z > SELECT_Z)
    assert significantly_lower(ref - 0.03, ref + 1e-3 * rng.standard_normal(400))
    assert not significantly_lower(ref + 0.03, ref)  # higher, not lower
    assert not significantly_lower(ref, ref)  # no difference at all
    assert not significantly_lower(ref[:1] - 1.0, ref[:1])  # one sample: no evidence


def _captured_tests(monkeypatch):
    """The (terms, reference) pairs that fit hands to significantly_lower."""
    calls = []
    original = _pou.significantly_lower

    def spy(terms, reference):
        calls.append((np.array(terms), np.array(reference)))
        return original(terms, reference)

    monkeypatch.setattr(_pou, "significantly_lower", spy)
    return calls


def test_auto_rho_selection_per_patch_where_the_detail_varies():
    rng = np.random.default_rng(21)
    X = rng.uniform(size=(2000, 2))

    def f(X):  # fine detail on the left half, a plane on the right: one rho is a compromise
        return np.where(X[:, 0] < 0.5, np.sin(30 * X[:, 0]) * np.cos(30 * X[:, 1]), X[:, 1])

    y = f(X) + 0.05 * rng.standard_normal(2000)
    auto = PartitionOfUnityTPSCV(patch_size=40).fit(X, y)
    assert auto.rho_selection_ == "per_patch"
    per = PartitionOfUnityTPSCV(patch_size=40, rho_selection="per_patch").fit(X, y)
    assert_array_equal(auto.patch_rhos_, per.patch_rhos_)
    assert auto.rho_ == per.rho_ and auto.best_error_ == per.best_error_
    assert_array_equal(auto.cv_results_["loo_error"], per.cv_results_["loo_error"])
    assert_array_equal(auto.predict(X[:200]), per.predict(X[:200]))
    glob = PartitionOfUnityTPSCV(patch_size=40, rho_selection="global").fit(X, y)
    Xt = rng.uniform(size=(2000, 2))
    assert np.mean((auto.predict(Xt) - f(Xt)) ** 2) < np.mean((glob.predict(Xt) - f(Xt)) ** 2)
    # One smooth surface, one noise level: one rho for the data.
    Xs, ys = _surface(2000, seed=51, noise=0.1)
    auto = PartitionOfUnityTPSCV(patch_size=40).fit(Xs, ys)
    assert auto.rho_selection_ == "global"
    glob = PartitionOfUnityTPSCV(patch_size=40, rho_selection="global").fit(Xs, ys)
    assert auto.rho_ == glob.rho_ and np.all(auto.patch_rhos_ == glob.rho_)
    assert_array_equal(auto.cv_results_["loo_error"], glob.cv_results_["loo_error"])
    assert_array_equal(auto.predict(Xs[:200]), glob.predict(Xs[:200]))
    # The per-patch alternative costs up to every patch's path: tried only where
    # the evaluation decomposed at least 1 / PER_PATCH_COST of the patches.
    with mock.patch("skrbf._pou.PER_PATCH_COST", 0.5):  # never: always global
        assert PartitionOfUnityTPSCV(patch_size=40).fit(X, y).rho_selection_ == "global"
    with mock.patch("skrbf._pou.significantly_lower", wraps=_pou.significantly_lower) as test:
        few = PartitionOfUnityTPSCV(patch_size=40, n_select=150).fit(X, y)
    assert few.rho_selection_ == "global" and test.call_count == 0
    prep = _pou._prepare(few, _pou._validate(few, X, y, None, [40]), 40)
    locs = evaluation_subset(prep.cover, prep.W, 150).locations
    assert few.n_patches_ > _pou.PER_PATCH_COST * covering_patches(prep.cover, prep.W, locs).size
    # GCV has no leave-one-out losses to cross-fit: "auto" is "global" there.
    gcv = PartitionOfUnityTPSCV(patch_size=40, criterion="gcv").fit(X, y)
    assert gcv.rho_selection_ == "global"
    assert (
        gcv.rho_
        == PartitionOfUnityTPSCV(patch_size=40, criterion="gcv", rho_selection="global")
        .fit(X, y)
        .rho_
    )


def test_auto_rho_selection_cross_fit_equals_naive_refits(monkeypatch):
    X, y = _surface(45, seed=6, noise=0.2)
    rhos = np.array([1e-4, 1e-2, 1.0])
    calls = _captured_tests(monkeypatch)
    cv = PartitionOfUnityTPSCV(rhos, patch_size=12, overlap=2.0, n_select=None).fit(X, y)
    assert cv.n_patches_ > 5
    ((cross_terms, global_terms),) = calls
    patches = _patches_of(cv, X)
    # fold: parity of each distinct location's index
    fold = _pou._validate(cv, X, y, None, [12]).inp.group_of % 2 == 1
    N, R = X.shape[0], rhos.size
    loo_p = []  # loo_p[p][k, r]: patch p's prediction at its k-th member, left out, at rhos[r]
    for m, _ in patches:
        out = np.empty((m.size, R))
        for r, rho in enumerate(rhos):
            for k, i in enumerate(m):
                keep = m[m != i]
                out[k, r] = (
                    ThinPlateSplineRegressor(rho).fit(X[keep], y[keep]).predict(X[i : i + 1])[0]
                )
        loo_p.append(out)
    rows = np.concatenate([m for m, _ in patches])
    W, _ = normalize_weights(rows, np.concatenate([v for _, v in patches]), N)
    cross = np.zeros(N)
    blended = np.zeros((N, R))
    start = 0
    for (m, v), out in zip(patches, loo_p, strict=True):
        losses = (y[m, None] - out) ** 2
        # each fold's choice: its members' losses weighted by the patch weights
        choice = {
            f: int(np.argmin((v[fold[m] == f, None] * losses[fold[m] == f]).sum(axis=0)))
            for f in (False, True)
        }
        Wp = W[start : start + m.size]
        start += m.size
        # a point sees the choice of the other fold
        cross[m] += Wp * out[np.arange(m.size), [choice[not fold[i]] for i in m]]
        blended[m] += Wp[:, None] * out
    assert_allclose(cross_terms, (y - cross) ** 2, rtol=1e-7, atol=1e-12)
    best = int(np.argmin(((y[:, None] - blended) ** 2).mean(axis=0)))
    assert rhos[best] == cv.rho_
    assert_allclose(global_terms, (y - blended[:, best]) ** 2, rtol=1e-7, atol=1e-12)
    expected = _pou.significantly_lower(cross_terms, global_terms)
    assert cv.rho_selection_ == ("per_patch" if expected else "global")


def test_auto_rho_selection_identical_for_every_n_jobs():
    rng = np.random.default_rng(21)
    X = rng.uniform(size=(1500, 2))
    f = np.where(X[:, 0] < 0.5, np.sin(30 * X[:, 0]) * np.cos(30 * X[:, 1]), X[:, 1])
    y = f + 0.05 * rng.standard_normal(1500)
    one = PartitionOfUnityTPSCV(patch_size=40, n_jobs=1).fit(X, y)
    assert one.rho_selection_ == "per_patch"
    with joblib.parallel_config(n_jobs=2):
        two = PartitionOfUnityTPSCV(patch_size=40).fit(X, y)
    with threadpoolctl.threadpool_limits(1):
        single = PartitionOfUnityTPSCV(patch_size=40).fit(X, y)
    for other in (two, single):
        assert other.rho_selection_ == "per_patch"
        assert_array_equal(other.patch_rhos_, one.patch_rhos_)
        assert_array_equal(other.predict(X[:100]), one.predict(X[:100]))
