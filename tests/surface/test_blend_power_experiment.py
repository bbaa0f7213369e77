"""The blend_power options of benchmarks/exp_surface_levers.py on a tiny cloud."""

import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
if not (BENCHMARKS / "exp_surface_levers.py").is_file():  # an installed package
    pytest.skip("benchmarks/ is not next to the tests", allow_module_level=True)
sys.path.insert(0, str(BENCHMARKS))

import _surface_peers as sp  # noqa: E402
import exp_surface_levers as levers  # noqa: E402

from skrbf.surface import LocalTPSSmoother  # noqa: E402
from skrbf.surface._held_out import (  # noqa: E402
    HELD_OUT_FRACTION,
    held_out_error,
    held_out_split,
    reference_directions,
)


def test_held_out_powers_score_one_fit_with_each_power(monkeypatch):
    (cloud,) = sp.clouds([], ["torus"], [1.0], 600)
    monkeypatch.setattr(levers, "POWERS", [2.0, 0.5])
    lines = []
    levers.run_held_out_powers(cloud, [20], {"n_passes": 1}, out=lambda s, **_: lines.append(s))
    assert len(lines) == 1
    assert "k=20: 18 of the kept points, fitted with power 2" in lines[0]
    printed = lines[0].split("held-out by power ")[1].split(" (")[0]
    scores = {float(a): float(b) for a, b in (p.split(": ") for p in printed.split(", "))}
    X = cloud.noisy
    held = held_out_split(X.shape[0], HELD_OUT_FRACTION, 0)
    ref = reference_directions(X[~held], X[held], 20)
    sm = LocalTPSSmoother(n_neighbors=18, blend=True, n_passes=1, random_state=0).fit(X[~held])
    assert scores[2.0] == pytest.approx(held_out_error(sm, X[held], ref), rel=1e-5)
    sm.blend_power_ = 0.5
    assert scores[0.5] == pytest.approx(held_out_error(sm, X[held], ref), rel=1e-5)
    assert scores[0.5] != scores[2.0]


def test_blend_power_option_is_passed_on(monkeypatch):
    seen = []

    def fake_run(cloud, variant, ks, extra, out=print):
        seen.append(extra)

    monkeypatch.setattr(levers, "run_variant", fake_run)
    monkeypatch.setattr(levers, "cloud_from_spec", lambda spec, n: None)
    for arg, want in [("auto", "auto"), ("1", 1.0), ("2,0.5", (2.0, 0.5))]:
        levers.main(["--clouds", "torus:1", "--variants", "blend", "--blend-power", arg])
        assert seen[-1]["blend_power"] == want
