"""The surface benchmark's helpers (benchmarks/_surface_peers.py) on tiny clouds.

The non-peer path (test clouds, metrics, the grid search, the saved-output
parser and the RST table) runs everywhere; the real peers only where their
optional packages are installed.
"""

import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from skrbf.surface import LocalTPSSmoother

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
if not (BENCHMARKS / "_surface_peers.py").is_file():  # an installed package without benchmarks
    pytest.skip("benchmarks/ is not next to the tests", allow_module_level=True)
sys.path.insert(0, str(BENCHMARKS))

import _surface_peers as sp  # noqa: E402
import exp_surface_levers as levers  # noqa: E402


def _torus(n=1000, level=1.0):
    (cloud,) = sp.clouds([], ["torus"], [level], n)
    return cloud


def test_cloud_metrics_of_the_noisy_and_the_clean_points():
    cloud = _torus()
    assert cloud.name == "torus 1 h"
    noisy = cloud.metrics(cloud.noisy)
    assert noisy["surface"] == pytest.approx(1.0)
    assert noisy["vertex"] == pytest.approx(1.0)
    # Gaussian noise of h per coordinate: RMS distance to the surface about h
    assert 0.5 < noisy["rms_h"] < 1.5
    clean = cloud.metrics(cloud.clean)
    assert clean["surface"] < 1e-12 and clean["vertex"] == 0.0


def _knn_mean(points, *, k):
    """A toy peer: each point replaced by the mean of its k nearest neighbours."""
    from scipy.spatial import cKDTree

    _, idx = cKDTree(points).query(points, k)
    return points[idx].mean(axis=1)


def test_tune_extends_past_the_grid_edge_and_reports_the_best():
    cloud = _torus()
    peer = sp.Peer("toy", "numpy", _knn_mean, sp._grid(k=[2, 3]))
    params, m, dt, edge = sp.tune(peer, cloud)
    # averaging 2 or 3 neighbours is too little: the search goes past k = 3
    assert params["k"] > 3
    assert m == cloud.metrics(_knn_mean(cloud.noisy, **params))
    assert dt >= 0.0 and isinstance(edge, bool)
    tried = [2, 3, params["k"]]
    worse = [cloud.metrics(_knn_mean(cloud.noisy, k=k))["surface"] for k in tried[:2]]
    assert all(m["surface"] < w for w in worse)


def test_a_failing_peer_is_reported_not_fatal():
    def broken(points, *, k):
        raise RuntimeError("no")

    peer = sp.Peer("broken", "numpy", broken, sp._grid(k=[1, 2]))
    with pytest.warns(UserWarning, match="broken"):
        assert sp.tune(peer, _torus()) is None


def _collect(lines):
    def out(text, flush=False):
        lines.append(text)

    return out


def test_run_without_peers_then_the_saved_output_gives_the_table(monkeypatch):
    # the runner, not the smoothing: its skrbf rows by the (faster) unblended smoother
    monkeypatch.setattr(sp, "LocalTPSSmoother", partial(LocalTPSSmoother, blend=False))
    assert sp.available("surely_not_an_installed_module_xyz") is None
    assert sp.available("numpy") == np.__version__
    lines = []
    missing = sp.Peer("absent", "surely_not_an_installed_module_xyz", _knn_mean, [{"k": 2}])
    sp.PEERS.append(missing)
    try:
        rows = sp.run([], ["torus", "cap"], [1.0], 1000, peer_names={"absent"}, out=_collect(lines))
    finally:
        sp.PEERS.remove(missing)
    # a peer whose package is missing is skipped with a note
    assert any("not installed: surely_not_an_installed_module_xyz" in line for line in lines)
    assert [(r[0], r[1]) for r in rows] == [
        ("torus 1 h", "skrbf LocalTPSSmoother()"),
        ("cap (boundary) 1 h", "skrbf LocalTPSSmoother()"),
    ]
    for row in rows:
        assert 0.0 < row[3]["surface"] < 1.0  # the smoother reduces the noise
    parsed = sp.rows_from_log([lines])
    assert [(r[0], r[1], r[2]) for r in parsed] == [(r[0], r[1], r[2]) for r in rows]
    for got, want in zip(parsed, rows, strict=True):
        for key in ("surface", "rms_h", "vertex"):
            assert got[3][key] == pytest.approx(want[3][key], abs=5e-4)
    table = sp.rst_table(parsed)
    assert table.startswith(".. list-table::")
    assert table.count("   * - ") == 3  # header and two rows
    assert f"{rows[0][3]['surface']:.3f}" in table
    # a repeated (cloud, method) is left out; a peer row of that repeat run gets a dagger
    again = [*lines, sp._row(("torus 1 h", "CGAL jet", "k=24", rows[0][3], 1.0, 0.5))]
    parsed = sp.rows_from_log([lines, again])
    assert [r[1] for r in parsed] == ["skrbf LocalTPSSmoother()"] * 2 + ["CGAL jet"]
    assert parsed[-1][2] == "k=24 (†)"


def test_lever_experiment_variants():
    assert levers._spec("default") == (False, 50, False)
    assert levers._spec("blend") == (True, 50, False)
    assert levers._spec("blend_k100_w") == (True, 100, True)
    assert levers._spec("autok") == (False, "auto", False)
    with pytest.raises(ValueError, match="unknown variant"):
        levers._spec("nonsense")
    with pytest.raises(ValueError, match="blend only"):
        levers._spec("k100_w")
    lines = []
    levers.run_variant(_torus(), "autok", [20, 40], {"n_passes": 1}, out=_collect(lines))
    assert len(lines) == 3  # each candidate, then the choice
    assert lines[-1].split()[3] == "autok"


def test_bands_variant_prints_the_band_and_its_scores():
    # an 800-point torus at 0.25 h: the low band, the two sizes' criteria
    lines = []
    levers.run_variant(_torus(800, level=0.25), "bands", [], {"n_select": 200}, out=_collect(lines))
    (line,) = lines
    assert line.split()[3] == "bands"
    assert "band low (30: " in line and " 50: " in line
    assert "blend_=True" in line


@pytest.mark.parametrize(
    ("module", "peer"),
    [("CGAL", "CGAL jet"), ("open3d", "Open3D smooth_mls"), ("pymeshlab", "MeshLab APSS")],
)
def test_real_peer_on_a_tiny_cloud(module, peer):
    pytest.importorskip(module)
    cloud = _torus()
    (p,) = [p for p in sp.PEERS if p.name == peer]
    params = p.grid[0]
    kwargs = dict(params, h=cloud.h) if p.needs_h else params
    out = p.run(cloud.noisy, **kwargs)
    assert out.shape == cloud.noisy.shape and np.all(np.isfinite(out))
    assert cloud.metrics(out)["surface"] < 1.0
