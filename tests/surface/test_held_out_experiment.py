"""The held-out size choice of benchmarks/exp_surface_levers.py on a tiny cloud."""

import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
if not (BENCHMARKS / "exp_surface_levers.py").is_file():  # an installed package
    pytest.skip("benchmarks/ is not next to the tests", allow_module_level=True)
sys.path.insert(0, str(BENCHMARKS))

import _surface_peers as sp  # noqa: E402
import exp_surface_levers as levers  # noqa: E402

from skrbf.surface import LocalTPSSmoother  # noqa: E402


def test_blend_heldout_prints_each_size_then_the_choice_on_all_points():
    (cloud,) = sp.clouds([], ["torus"], [1.0], 800)
    lines = []
    levers.run_variant(
        cloud, "blend_heldout", [20, 40], {"n_passes": 1}, out=lambda s, **_: lines.append(s)
    )
    assert len(lines) == 3
    assert "blend_heldout k=20: 18 of the kept points" in lines[0]
    assert "blend_heldout k=40: 36 of the kept points" in lines[1]
    scores = [float(line.split("held-out ")[1].split()[0]) for line in lines[:2]]
    chosen = (20, 40)[int(np.argmin(scores))]
    assert lines[2].split()[3] == "blend_heldout"
    assert f"k{chosen} " in lines[2]
    ref = LocalTPSSmoother(
        blend=True,
        neighbor_sizes=(20, 40),
        neighbor_selection="held_out",
        n_passes=1,
        random_state=0,
    ).fit(cloud.noisy)
    assert ref.n_neighbors_ == chosen
    np.testing.assert_allclose(list(ref.neighbor_scores_.values()), scores, rtol=1e-5)


def test_criterion_bias_experiment_on_a_tiny_plane():
    import exp_surface_criterion_bias as bias

    lines = []
    rows = bias.run(400, 1.0, [12], out=lambda s, **_: lines.append(s))
    assert [r[:2] for r in rows] == [(12, 1), (12, 2)]
    assert len(lines) == 2
    for _, _, score, ref, common, ratio in rows:
        assert np.isfinite([score, ref, common]).all()
        assert 0.0 < ratio < 1.0  # the smoothing brings the points closer to the plane


def test_jet_variant_reproduces_a_plane_and_smooths_the_torus():
    rng = np.random.default_rng(0)
    plane = np.column_stack([rng.uniform(-1, 1, (200, 2)), np.zeros(200)])
    np.testing.assert_allclose(levers.jet_smooth(plane, 20)[:, 2], 0.0, atol=1e-12)
    (cloud,) = sp.clouds([], ["torus"], [1.0], 800)
    lines = []
    levers.run_variant(cloud, "jet30", [], {}, out=lambda s, **_: lines.append(s))
    assert len(lines) == 1 and lines[0].split()[3] == "jet30"
    assert float(lines[0].split()[4]) < 1.0


def test_leverages_fall_with_the_neighborhood_size():
    # a point's influence on its own output is about 1 / (the points averaged):
    # between 0 and 1, and smaller for larger neighborhoods, blended or not
    (cloud,) = sp.clouds([], ["torus"], [1.0], 800)
    X = cloud.noisy
    lev = {}
    for blend in (False, True):
        for k in (15, 40):
            sm = LocalTPSSmoother(k, blend=blend, rhos=[1e4], degree=1, n_passes=1).fit(X)
            if blend:
                lev[blend, k] = levers._blended_leverage(sm, m=200)
            else:
                lev[blend, k] = levers._unblended_leverage(sm, X)
    for blend in (False, True):
        assert 0.0 < lev[blend, 40] < lev[blend, 15] < 1.0
    # a plane fitted to k points, its own point near their centroid: about 1 / k
    assert lev[False, 40] == pytest.approx(1 / 40, rel=0.3)


def test_evidence_leverage_prints_both_candidates():
    (cloud,) = sp.clouds([], ["torus"], [1.0], 800)
    lines = []
    levers.run_variant(
        cloud, "evidence_leverage", [], {"n_passes": 1}, out=lambda s, **_: lines.append(s)
    )
    (line,) = lines
    assert "plain45 leverage" in line and "blend27 leverage" in line
    assert line.count("corrected") == 6
