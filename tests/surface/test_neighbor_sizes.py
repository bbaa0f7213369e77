"""LocalTPSSmoother(neighbor_sizes=...): the neighborhood size chosen by the criterion."""

import numpy as np
import pytest

from skrbf.surface import LocalTPSSmoother
from skrbf.surface._neighbor_sizes import check_neighbor_sizes


def _cloud(n=300, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0]) * np.cos(uv[:, 1])])
    return clean, clean + rng.normal(scale=0.03, size=clean.shape)


@pytest.mark.parametrize("blend", [False, True])
def test_keeps_the_size_with_the_smallest_criterion(blend):
    _, noisy = _cloud()
    common = {"n_passes": 1, "n_select": 120, "random_state": 0, "blend": blend}
    sizes = (12, 25, 40)
    chosen = LocalTPSSmoother(neighbor_sizes=[40, 12, 25], **common).fit(noisy)
    direct = {k: LocalTPSSmoother(n_neighbors=k, **common).fit(noisy) for k in sizes}
    scores = {k: float(s.pass_scores_[-1]) for k, s in direct.items()}
    assert chosen.neighbor_scores_ == pytest.approx(scores, rel=1e-12)
    best = min(sizes, key=scores.get)
    assert chosen.n_neighbors_ == best
    ref = direct[best]
    np.testing.assert_array_equal(chosen.smoothed_points_, ref.smoothed_points_)
    np.testing.assert_array_equal(chosen.neighbors_, ref.neighbors_)
    np.testing.assert_array_equal(chosen.rho_, ref.rho_)
    np.testing.assert_array_equal(chosen.outlier_mask_, ref.outlier_mask_)
    # the fitted surfaces are the chosen size's: transform and local_surface agree
    q = noisy[:20] + 0.01
    np.testing.assert_array_equal(chosen.transform(q), ref.transform(q))
    np.testing.assert_array_equal(chosen.local_surface(3)["grid"], ref.local_surface(3)["grid"])
    assert chosen.n_neighbors == 50  # the parameter is left as given


def test_only_the_kept_size_makes_its_last_fits(monkeypatch):
    # the scores come before the last pass's fits: the other sizes stop there
    from skrbf.surface import _local, _neighbor_sizes

    _, noisy = _cloud()
    calls = []
    fit_heights = _local._fit_heights

    def counted(frames, *args, **kwargs):
        calls.append((frames.neighborhoods.k, kwargs.get("full", True)))
        return fit_heights(frames, *args, **kwargs)

    monkeypatch.setattr(_local, "_fit_heights", counted)
    common = {"n_passes": 2, "refine": "fit", "n_select": 120, "random_state": 0, "blend": False}
    chosen = LocalTPSSmoother(neighbor_sizes=[12, 25], **common).fit(noisy)
    # each size's first pass (full=False), the kept size's last one only
    assert calls == [(12, False), (25, False), (chosen.n_neighbors_, True)]
    assert not hasattr(chosen, "_finish_fit")
    # with keep_all every size is finished
    calls.clear()
    sub = LocalTPSSmoother(**common)
    _, _, fits = _neighbor_sizes.fit_neighbor_sizes(sub, noisy, (12, 25), keep_all=True)
    assert sorted(c for c in calls if c[1]) == [(12, True), (25, True)]
    assert all(hasattr(f, "smoothed_points_") for f in fits)


def test_neighbor_sizes_with_degree_average():
    _, noisy = _cloud(200)
    common = {"n_passes": 1, "n_select": 80, "random_state": 0, "degree": "average"}
    chosen = LocalTPSSmoother(neighbor_sizes=(20, 30), **common).fit(noisy)
    ref = LocalTPSSmoother(n_neighbors=chosen.n_neighbors_, **common).fit(noisy)
    np.testing.assert_array_equal(chosen.smoothed_points_, ref.smoothed_points_)
    assert len(chosen.estimators_) == 2


def test_fewer_points_than_n_neighbors_is_fine_when_sizes_fit():
    _, noisy = _cloud(40)
    s = LocalTPSSmoother(neighbor_sizes=(10, 20), degree=1, n_passes=1, random_state=0)
    assert s.fit_transform(noisy).shape == noisy.shape
    assert s.n_neighbors_ in (10, 20)


@pytest.mark.parametrize(
    ("sizes", "error", "match"),
    [
        ([], ValueError, "at least one"),
        ([4, 10], ValueError, "at least 5"),
        ([10, 2.5], TypeError, "integers"),
        ([True], TypeError, "integers"),
        ([10, 500], ValueError, "more than the 300 points"),
    ],
)
def test_bad_sizes(sizes, error, match):
    _, noisy = _cloud()
    with pytest.raises(error, match=match):
        LocalTPSSmoother(neighbor_sizes=sizes).fit(noisy)


def test_check_neighbor_sizes_sorts_and_merges():
    assert check_neighbor_sizes([50, 10, np.int64(50)], 100) == (10, 50)
    assert check_neighbor_sizes(30, 100) == (30,)
