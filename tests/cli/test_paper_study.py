"""The paper's study (``skrbf paper``): its numbers against independent
fits, the qualitative results the paper reports, and the written outputs."""

import sys
import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree
from sklearn.utils import Bunch

import skrbf.cli._paper as paper
from skrbf import ThinPlateSplineCV, ThinPlateSplineRegressor
from skrbf._core._bootstrap import draw_bootstrap
from skrbf.cli._paper import PAPER_RHOS, StudyConfig, run_study, write_outputs
from skrbf.datasets import load_bunny
from skrbf.exceptions import ConditioningWarning

SMALL = dict(
    n_points=40,
    n_neighbors=15,
    n_bootstraps=10,
    noise_levels=(0, 0.5, 1.0),
    neighbor_pool="all",
    data_driven_grid=False,
)
# The qualitative claims do not all hold on SMALL (see test_small_config_grid_end):
# with k = 15 the paper's grid reaches the plane limit early and the curves are flat
# there. This is the smallest configuration tried on which they all hold.
BIGGER = dict(SMALL, n_points=80, n_neighbors=50)


def _run(cfg):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run_study(cfg, progress=None)
    return res, caught


@pytest.fixture(scope="module")
def small():
    return _run(StudyConfig(**SMALL))


@pytest.fixture(scope="module")
def bigger():
    return _run(StudyConfig(**BIGGER))[0]


def _nn_dist_mean(P):
    return float(cKDTree(P).query(P, k=2)[0][:, 1].mean())


# ----------------------------------------------------------------- numbers
def test_structure_and_h(small):
    res, caught = small
    assert not [w for w in caught if issubclass(w.category, ConditioningWarning)]
    assert [lv["level"] for lv in res["levels"]] == [0, 0.5, 1.0]
    V = load_bunny().vertices
    assert res["h_clean"] == pytest.approx(_nn_dist_mean(V), rel=1e-12)
    lv0 = res["levels"][0]
    assert lv0["h_all"] == pytest.approx(_nn_dist_mean(V), rel=1e-12)
    assert lv0["h_sample"] == pytest.approx(_nn_dist_mean(V[res["sample_idx"]]), rel=1e-12)
    # noise changes h (on the bunny's even mesh, jitter makes nearest neighbors nearer)
    assert all(lv["h_all"] != lv0["h_all"] and lv["h_all"] > 0 for lv in res["levels"][1:])
    assert res["sample_idx"].shape == (40,) and np.unique(res["sample_idx"]).size == 40
    for lv in res["levels"]:
        g = lv["grids"]["paper"]
        np.testing.assert_array_equal(g["rhos"], PAPER_RHOS)
        assert g["chosen_index"] == int(np.argmin(g["bootstrap_loo_error"]))
        assert g["chosen_rho"] == PAPER_RHOS[g["chosen_index"]]
        XY, Z, pts = lv["neighborhoods"]
        assert XY.shape == (40, 15, 2) and Z.shape == (40, 15) and pts.shape == (40, 15, 3)


def test_neighborhoods_are_knn_among_all_vertices(small):
    res, _ = small
    V = load_bunny().vertices
    _, Z, pts = res["levels"][0]["neighborhoods"]
    _, nn = cKDTree(V).query(V[res["sample_idx"]], k=15)
    np.testing.assert_array_equal(pts, V[nn])
    np.testing.assert_array_equal(Z, V[nn][:, :, 2])


def test_errors_equal_independent_fits(small):
    """Tables 2-5 recomputed with ThinPlateSplineCV per neighborhood.

    The bootstrap sets are redrawn as the study draws them: a RandomState
    seeded with ``seed`` gives the sample, then per level one set of B
    bootstrap draws per neighborhood.
    """
    res, _ = small
    cfg = res["config"]
    rng = np.random.RandomState(cfg.seed)
    sample = np.sort(rng.choice(load_bunny().vertices.shape[0], cfg.n_points, replace=False))
    np.testing.assert_array_equal(sample, res["sample_idx"])
    for lv in res["levels"]:
        XY, Z, _ = lv["neighborhoods"]
        train, err1 = [], []
        for xy, z in zip(XY, Z, strict=True):
            splits = draw_bootstrap(z.size, cfg.n_bootstraps, rng)
            cv = ThinPlateSplineCV(
                rhos=PAPER_RHOS, cv=splits, loss="absolute", scale_rho_by_size=False, refit=False
            )
            with warnings.catch_warnings():
                # B = 10 leaves a few points in every set: both sides drop them from Eq. 7
                warnings.filterwarnings("ignore", ".*points were in every bootstrap set")
                warnings.simplefilter("ignore", ConditioningWarning)
                cv.fit(xy, z)
            train.append(cv.cv_results_["training_error"])
            err1.append(cv.cv_results_["bootstrap_loo_error"])
        g = lv["grids"]["paper"]
        np.testing.assert_allclose(g["training_error"], np.mean(train, axis=0), rtol=1e-6)
        np.testing.assert_allclose(g["bootstrap_loo_error"], np.mean(err1, axis=0), rtol=1e-6)


def test_training_error_equals_regressor_fits(small):
    res, _ = small
    lv = res["levels"][1]
    XY, Z, _ = lv["neighborhoods"]
    for j in (2, 7, 13):
        errs = [
            np.abs(ThinPlateSplineRegressor(rho=PAPER_RHOS[j]).fit(xy, z).predict(xy) - z).mean()
            for xy, z in zip(XY, Z, strict=True)
        ]
        assert lv["grids"]["paper"]["training_error"][j] == pytest.approx(np.mean(errs), rel=1e-6)


# -------------------------------------------------------- qualitative results
def _check_training_error_increases(res):
    for lv in res["levels"]:
        tr = lv["grids"]["paper"]["training_error"]
        assert np.all(np.diff(tr) >= 0), lv["level"]
        assert tr[0] < 1e-6 * lv["h_all"]  # rho = 0 interpolates
        assert tr[-1] > tr[0]


def _check_no_noise_near_interpolation(res):
    lv0 = res["levels"][0]
    assert lv0["level"] == 0
    # rho = 0 or the smallest positive grid value
    assert lv0["grids"]["paper"]["chosen_index"] <= 1


def test_small_config_training_error_and_no_noise(small):
    res, _ = small
    _check_training_error_increases(res)
    _check_no_noise_near_interpolation(res)


def test_bigger_training_error_increases(bigger):
    _check_training_error_increases(bigger)


def test_bigger_no_noise_near_interpolation(bigger):
    _check_no_noise_near_interpolation(bigger)


def test_bigger_noisy_interior_minimum(bigger):
    for lv in bigger["levels"][1:]:
        e = lv["grids"]["paper"]["bootstrap_loo_error"]
        j = int(np.argmin(e))
        assert 0 < j < e.size - 1, (lv["level"], e)
        assert e[j] < e[0] and e[j] < e[-1]


def test_bigger_chosen_rho_grows_with_noise(bigger):
    chosen = [lv["grids"]["paper"]["chosen_rho"] for lv in bigger["levels"]]
    assert np.all(np.diff(chosen) >= 0), chosen
    assert chosen[-1] > chosen[0]


def test_small_config_grid_end(small):
    """On SMALL the noise-0.5 curve is flat beyond 1e-4 (the plane limit):
    documents why the qualitative claims are tested on BIGGER."""
    res, _ = small
    e = res["levels"][1]["grids"]["paper"]["bootstrap_loo_error"]
    tail = e[PAPER_RHOS >= 1e-4]
    assert (tail.max() - tail.min()) / tail.min() < 1e-2
    assert e[0] > 1.2 * e.min()  # interpolation is clearly worse


def test_local_frame_variant():
    res, _ = _run(StudyConfig(**dict(SMALL, frame="local", noise_levels=(0, 1.0))))
    for lv in res["levels"]:
        g = lv["grids"]["paper"]
        assert np.all(np.isfinite(g["bootstrap_loo_error"]))
        assert np.all(np.diff(g["training_error"]) >= 0)
        assert g["training_error"][0] < 1e-6 * lv["h_all"]
    # at noise 1 smoothing beats interpolation
    e = res["levels"][1]["grids"]["paper"]["bootstrap_loo_error"]
    assert e.min() < e[0]


def test_data_driven_grid():
    res, _ = _run(StudyConfig(**dict(SMALL, data_driven_grid=True, n_grid=12, noise_levels=(1.0,))))
    g = res["levels"][0]["grids"]["data-driven"]
    assert g["rhos"].shape == (12,) and g["rhos"][0] == 0.0
    assert np.all(np.diff(g["rhos"]) > 0)
    assert g["chosen_rho"] == g["rhos"][np.argmin(g["bootstrap_loo_error"])]
    assert np.all(np.diff(g["training_error"]) >= 0)


# ------------------------------------------------ duplicates / conditioning
def _cloud_with_twins():
    """A bunny-sized height field with exact and near-duplicate (x, y) sites."""
    g = np.arange(20) * 1e-3
    X, Y = np.meshgrid(g, g)
    xy = np.column_stack([X.ravel(), Y.ravel()])
    V = np.column_stack([xy, 3e-3 * np.sin(200 * xy[:, 0]) + 0.1 * xy[:, 1]])
    pick = np.random.default_rng(0).choice(len(V), 40, replace=False)
    twins = V[pick].copy()
    twins[:20, 0] += 1e-13  # near-duplicates: numerically singular at rho = 0
    twins[:, 2] += 5e-4  # a different z (half the spacing) at the same (x, y)
    return np.vstack([V, twins])


def test_near_duplicate_sites(monkeypatch):
    V = _cloud_with_twins()
    monkeypatch.setattr(paper, "load_bunny", lambda: Bunch(vertices=V, faces=np.zeros((0, 3))))
    cfg = StudyConfig(
        n_points=60,
        n_neighbors=15,
        n_bootstraps=10,
        noise_levels=(0.0,),
        neighbor_pool="all",
        data_driven_grid=False,
    )
    with pytest.warns(ConditioningWarning, match="numerically singular at rho = 0"):
        res = run_study(cfg, progress=None)
    lv = res["levels"][0]
    assert lv["merged"] > 0 and lv["singular_at_zero"] > 0
    g, h = lv["grids"]["paper"], lv["h_all"]
    for key in ("training_error", "bootstrap_loo_error"):
        assert np.all(np.isfinite(g[key]))
        assert np.all(g[key] < 100 * h), (key, g[key] / h)
    # twins 0.5 h apart in z cannot both be interpolated: the error stays of that order
    assert g["training_error"][0] < 0.5 * h


# ------------------------------------------------------------------ outputs
def test_write_outputs(small, tmp_path):
    pytest.importorskip("matplotlib")
    res, _ = small
    out = tmp_path / "study"
    files = write_outputs(res, out, progress=None)
    names = sorted(p.name for p in files)
    expect = ["tables.md", "fig2_error_curves.png"]
    expect += [f"errors_noise{lv}_paper.csv" for lv in (0, 0.5, 1.0)]
    expect += [f"fig_surfaces_noise{lv}.png" for lv in (0, 0.5, 1.0)]
    assert names == sorted(expect)
    assert sorted(p.name for p in out.iterdir()) == names
    for p in files:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 1000
    md = (out / "tables.md").read_text()
    assert "## Table 1: h for each noise level" in md
    for t_no, lv in enumerate(res["levels"], start=2):
        assert f"## Table {t_no} (paper grid): noise level {lv['level']}" in md
        assert f"| {lv['level']} | {lv['h_all']:.6g} | {lv['h_sample']:.6g} |" in md
        g = lv["grids"]["paper"]
        table = np.loadtxt(out / f"errors_noise{lv['level']}_paper.csv", delimiter=",", skiprows=1)
        np.testing.assert_allclose(table[:, 0], PAPER_RHOS)
        np.testing.assert_allclose(table[:, 1], g["training_error"], rtol=1e-12)
        np.testing.assert_allclose(table[:, 2], g["bootstrap_loo_error"], rtol=1e-12)
        # the bold row of the table is the minimum of the bootstrap LOO error
        j = int(np.argmin(table[:, 2]))
        assert f"| {PAPER_RHOS[j]:.4g} | **{table[j, 1]:.4f}** | **{table[j, 2]:.4f}** |" in md
    assert md.count("## Table") == 1 + len(res["levels"])
    assert "## Chosen rho per noise level" in md


def test_write_outputs_without_matplotlib(small, tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_mpl(name, *args, **kwargs):
        if name.startswith("matplotlib"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_mpl)
    messages = []
    files = write_outputs(small[0], tmp_path, progress=messages.append)
    assert {p.suffix for p in files} == {".md", ".csv"}
    assert any("matplotlib is not installed" in m for m in messages)


@pytest.mark.parametrize("fail_at", ["csv", "tables", "png"])
def test_failed_write_keeps_previous_outputs(small, tmp_path, monkeypatch, fail_at):
    # issue 10, item 1: every file is written atomically; a failure part-way
    # leaves the earlier run's files byte-identical and no temporary file
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    res = dict(small[0], levels=small[0]["levels"][:1])  # one level: fewer figures
    if fail_at != "png":  # the failure comes before the figures: tables only (faster)
        monkeypatch.setitem(sys.modules, "matplotlib", None)
    write_outputs(res, tmp_path, progress=None)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    res2 = dict(res, h_clean=2 * res["h_clean"])  # changes tables.md if it gets written
    real_savetxt, real_savefig = np.savetxt, Figure.savefig

    def savetxt(f, *args, **kwargs):
        if fail_at == "csv":
            f.write("0.1,0.2")
            raise OSError(28, "No space left on device")
        return real_savetxt(f, *args, **kwargs)

    def savefig(self, f, *args, **kwargs):
        if fail_at == "png":
            f.write(b"\x89PNG partial")
            raise OSError(27, "File too large")
        return real_savefig(self, f, *args, **kwargs)

    monkeypatch.setattr(paper.np, "savetxt", savetxt)
    monkeypatch.setattr(Figure, "savefig", savefig)
    if fail_at == "tables":
        real_atomic = paper.atomic_write

        def atomic(path, *args, **kwargs):
            if path.name == "tables.md":
                raise OSError(13, "Permission denied")
            return real_atomic(path, *args, **kwargs)

        monkeypatch.setattr(paper, "atomic_write", atomic)
    with pytest.raises(OSError):
        write_outputs(res2, tmp_path, progress=None)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after.keys() == before.keys()  # no temporary file left
    if fail_at == "png":
        # the tables were complete before the first figure failed; the figure is the old one
        assert after["fig2_error_curves.png"] == before["fig2_error_curves.png"]
        assert after["tables.md"].endswith(before["tables.md"][-40:])  # complete
        assert after["tables.md"] != before["tables.md"]
    else:
        assert after == before


# ------------------------------------------------ impossible settings (issue 10, item 8)
@pytest.mark.parametrize(
    ("change", "match"),
    [
        (dict(n_points=0), "n_points=0 must be at least 2"),
        (dict(n_points=10, n_neighbors=15), "n_neighbors=15 needs at least 15 points"),
        (dict(n_bootstraps=0), "n_bootstraps=0 must be at least 1"),
        (dict(n_neighbors=3), "n_neighbors=3 must be at least 4"),
        (dict(noise_levels=()), "must hold at least one level"),
        (dict(noise_levels=(0, np.nan)), "must be finite and >= 0"),
        (dict(neighbor_pool="some"), "neighbor_pool='some' must be one of sample, all"),
        (dict(frame="world"), "frame='world' must be one of model, local"),
        (dict(rhos=[-1.0]), "rhos=.* must be finite values >= 0"),
        (dict(n_points=True), "n_points=True must be an integer"),
        (dict(seed=2**32 - 2), "must be below"),
    ],
)
def test_run_study_rejects_impossible_settings(change, match, monkeypatch):
    monkeypatch.setattr(paper, "many_path_errors", None)  # never reached
    with pytest.raises(ValueError, match=match):
        run_study(StudyConfig(**change), progress=None)


def test_bootstrap_sets_keep_three_distinct_sites():
    rng = np.random.RandomState(0)
    group_of = np.arange(4)
    sets = paper._bootstrap_sets(group_of, 200, rng)
    assert all(np.unique(train).size >= 3 and test.size >= 1 for train, test in sets)
    again = paper._bootstrap_sets(group_of, 200, np.random.RandomState(0))
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(sets, again, strict=True))
    # valid draws are not redrawn: the same sets as draw_bootstrap for k = 50
    big = paper._bootstrap_sets(np.arange(50), 20, np.random.RandomState(1))
    ref = draw_bootstrap(50, 20, np.random.RandomState(1))
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(big, ref, strict=True))
    # two distinct sites among four points: no valid set exists
    with pytest.raises(ValueError, match="only 2 distinct sites"):
        paper._bootstrap_sets(np.array([0, 0, 1, 1]), 5, np.random.RandomState(0))
