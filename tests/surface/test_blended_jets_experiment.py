"""benchmarks/exp_surface_blended_jets.py: blended least-squares jets, on tiny clouds."""

import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
if not (BENCHMARKS / "exp_surface_blended_jets.py").is_file():  # an installed package
    pytest.skip("benchmarks/ is not next to the tests", allow_module_level=True)
sys.path.insert(0, str(BENCHMARKS))

import _surface_peers as sp  # noqa: E402
import exp_surface_blended_jets as bj  # noqa: E402

from skrbf.surface import LocalTPSSmoother  # noqa: E402


@pytest.mark.parametrize("degree", [1, 2])
def test_jets_are_least_squares_fits_with_exact_leave_one_out(degree):
    rng = np.random.default_rng(0)
    L = rng.normal(size=(3, 20, 3))
    coef, fitted, loo = bj._jets(L, degree)
    for p in range(3):
        u, v, w = L[p].T
        cols = [np.ones_like(u), u, v] + ([u * u, u * v, v * v] if degree == 2 else [])
        A = np.column_stack(cols)
        np.testing.assert_allclose(coef[p], np.linalg.lstsq(A, w, rcond=None)[0], atol=1e-12)
        np.testing.assert_allclose(fitted[p], A @ coef[p], atol=1e-12)
        for i in range(20):
            keep = np.arange(20) != i
            c = np.linalg.lstsq(A[keep], w[keep], rcond=None)[0]
            assert loo[p, i] == pytest.approx(A[i] @ c, rel=1e-9, abs=1e-12)


def test_blended_planes_on_a_plane_match_the_smoother_at_infinite_rho():
    # the least-squares plane is the thin plate spline's limit at infinite rho:
    # blended jets of degree 1 equal LocalTPSSmoother(blend=True) with planes
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(0, 1, (300, 2)), rng.normal(scale=0.01, size=300)])
    frames = bj.build_frames(X, X, 20, member_weights=bj._blend_weights)
    smoothed, crit = bj._blended_pass(frames, X, 1)
    ref = LocalTPSSmoother(
        n_neighbors=20, blend=True, degree=1, rhos=[1e12], n_passes=1, random_state=0
    ).fit(X)
    np.testing.assert_allclose(smoothed, ref.smoothed_points_, atol=1e-9)
    assert np.abs(smoothed[:, 2]).mean() < np.abs(X[:, 2]).mean()
    assert 0 < crit < 2 * np.abs(X[:, 2]).mean()


def test_run_prints_every_size_and_both_choices():
    (cloud,) = sp.clouds([], ["torus"], [1.0], 800)
    lines = []
    rows = bj.run(cloud, [20, 40], out=lambda s, **_: lines.append(s))
    assert len(lines) == 4
    assert "blendjet20" in lines[0] and "blendjet40" in lines[1]
    crit = [r[1] for r in rows]
    held = [r[2] for r in rows]
    assert all(np.isfinite(crit)) and all(np.isfinite(held))
    assert f"criterion picks K={(20, 40)[int(np.argmin(crit))]}" in lines[2]
    assert f"held-out picks K={(20, 40)[int(np.argmin(held))]}" in lines[3]
    for r in rows:  # smoothing helps on this cloud
        assert r[3] < 1.0


def test_run_compares_both_kinds_on_the_same_held_out_points():
    from skrbf.surface._held_out import (
        HELD_OUT_FRACTION,
        held_out_error,
        held_out_split,
        reference_directions,
    )

    (cloud,) = sp.clouds([], ["torus"], [1.0], 800)
    lines = []
    rows = bj.run(cloud, [20, 40], out=lambda s, **_: lines.append(s), tps_ks=[20])
    assert len(lines) == 6
    assert "tps20" in lines[4] and "directions of 40" in lines[4]
    tps_err = float(lines[4].split("held ")[1].split()[0])
    X = cloud.noisy
    held = held_out_split(X.shape[0], HELD_OUT_FRACTION, 0)
    direction = reference_directions(X[~held], X[held], 40)
    sm = LocalTPSSmoother(n_neighbors=18, blend=True, random_state=0).fit(X[~held])
    assert tps_err == pytest.approx(held_out_error(sm, X[held], direction), rel=1e-5)
    errors = {f"jets {r[0]}": r[2] for r in rows} | {"tps 20": tps_err}
    assert f"picks {min(errors, key=errors.get)} (" in lines[5]
