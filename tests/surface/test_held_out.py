"""Held-out comparison of neighborhood sizes (skrbf/surface/_held_out.py)."""

import numpy as np
import pytest

from skrbf._core._blend import patch_weight
from skrbf._core._multi import stacked_fits
from skrbf.surface import LocalTPSSmoother, _held_out
from skrbf.surface._frames import local_rows, to_local
from skrbf.surface._held_out import (
    _common_direction,
    blended_moves_at,
    fit_neighbor_sizes_held_out,
    held_out_error,
    held_out_split,
    reference_directions,
)
from skrbf.surface._local import _heights_at


def _paraboloid(n=400, noise=0.03, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.4 * uv[:, 0] ** 2 - 0.2 * uv[:, 1] ** 2])
    return clean, clean + rng.normal(scale=noise, size=clean.shape)


def _naive_moves(smoother, query):
    """Per query point: every fit of the smoother, refitted on its own, looped over."""
    kept = smoother._pass
    frames, sel, X = kept.frames, kept.selection, smoother._data_scaled
    out = np.zeros_like(query)
    for i, x in enumerate(query):
        b, M = np.zeros(3), np.zeros((3, 3))
        for j in range(X.shape[0]):
            _, L = local_rows(frames, X, [j])
            L = L[0]
            loc = to_local(
                x[None], np.array([[0]]), frames.origin[[j]], frames.basis[[j]], frames.radius[[j]]
            )[0, 0]
            reach2 = ((L[:, :2] - L[0, :2]) ** 2).sum(axis=1).max()
            w = patch_weight(((loc[:2] - L[0, :2]) ** 2).sum() / reach2)
            if w <= 0:
                continue
            deg = int(sel.degree[j])
            _, lam, a = stacked_fits(L[None, :, :2], L[None, :, 2], sel.rho[[j]], deg)
            s = _heights_at(
                L[None],
                lam,
                np.pad(a, ((0, 0), (0, 6 - a.shape[1]))),
                np.array([deg]),
                loc[None, None, :2],
            )[0, 0]
            nj = frames.basis[j, 2]
            b += w * (s - loc[2]) * frames.radius[j] * nj
            M += w * np.outer(nj, nj)
        if M.any():
            _, vecs = np.linalg.eigh(M)
            n = vecs[:, -1]
            out[i] = (n @ b) / (n @ M @ n) * n
    return out


def test_moves_equal_a_naive_loop_over_every_fit(monkeypatch):
    """Exact with every fit as a candidate; the default candidates miss little."""
    _, noisy = _paraboloid(300)
    held = held_out_split(300, 0.05, 0)
    sm = LocalTPSSmoother(n_neighbors=20, blend=True, random_state=0).fit(noisy[~held])
    query = noisy[held]
    kept = sm._pass
    args = (kept.frames, kept.selection, sm._data_scaled, query, sm._fits, _heights_at)
    naive = _naive_moves(sm, query)
    moves, covered = blended_moves_at(*args)
    assert covered.all()
    np.testing.assert_allclose(moves, naive, rtol=0.02, atol=1e-4 * np.abs(naive).max())
    monkeypatch.setattr(_held_out, "CANDIDATE_FACTOR", 100)  # every fit a candidate
    moves, covered = blended_moves_at(*args)
    np.testing.assert_allclose(moves, naive, rtol=1e-8, atol=1e-12)


def test_plane_moves_are_the_heights_exactly():
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-1, 1, (300, 2)), np.zeros(300)])
    query = np.column_stack([rng.uniform(-0.5, 0.5, (20, 2)), rng.normal(scale=0.05, size=20)])
    sm = LocalTPSSmoother(n_neighbors=20, degree=1, n_passes=1, random_state=0).fit(pts)
    kept = sm._pass
    moves, covered = blended_moves_at(
        kept.frames, kept.selection, sm._data_scaled, query, sm._fits, _heights_at
    )
    assert covered.all()
    np.testing.assert_allclose(
        query + moves, np.column_stack([query[:, :2], np.zeros(20)]), atol=1e-10
    )
    assert held_out_error(sm, query) == pytest.approx(np.abs(query[:, 2]).mean(), rel=1e-9)


def test_plane_crossings_along_given_directions_are_exact():
    """Along a tilted direction the crossing of a plane is ``-z / r_z`` (one secant step)."""
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(-1, 1, (300, 2)), np.zeros(300)])
    query = np.column_stack([rng.uniform(-0.4, 0.4, (15, 2)), rng.normal(scale=0.05, size=15)])
    r = rng.normal(size=(15, 3)) * [0.3, 0.3, 1.0]
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    sm = LocalTPSSmoother(n_neighbors=20, degree=1, n_passes=1, random_state=0).fit(pts)
    kept = sm._pass
    moves, covered = blended_moves_at(
        kept.frames, kept.selection, sm._data_scaled, query, sm._fits, _heights_at, r
    )
    assert covered.all()
    np.testing.assert_allclose(moves, (-query[:, 2] / r[:, 2])[:, None] * r, atol=1e-10)
    np.testing.assert_allclose((query + moves)[:, 2], 0.0, atol=1e-10)


def test_reference_directions_are_the_normals_of_a_plane():
    rng = np.random.default_rng(6)
    pts = np.column_stack([rng.uniform(-1, 1, (200, 2)), np.zeros(200)])
    r = reference_directions(pts, pts[:10] + [0.0, 0.0, 0.1], 30)
    np.testing.assert_allclose(np.abs(r[:, 2]), 1.0, atol=1e-12)


def test_common_direction_of_equal_normals_is_the_mean_move():
    n = np.array([0.0, 0.6, 0.8])
    w = np.array([0.2, 0.5, 0.3])
    m = np.array([1.0, -2.0, 4.0])
    b = (w * m) @ np.tile(n, (3, 1))
    M = w.sum() * np.outer(n, n)
    t, d = _common_direction(b[None], M[None])
    np.testing.assert_allclose(t[0] * d[0], (w @ m) / w.sum() * n, atol=1e-12)


def test_held_out_points_do_not_enter_the_fits():
    """Moving the held-out points changes their errors, never the fitted surface."""
    _, noisy = _paraboloid(300, seed=2)
    held = held_out_split(300, 0.1, 3)
    sm = LocalTPSSmoother(n_neighbors=20, blend=True, random_state=0)
    a = sm.fit(noisy[~held])
    query = noisy[held]
    kept = a._pass
    args = (kept.frames, kept.selection, a._data_scaled)
    moves, _ = blended_moves_at(*args, query, a._fits, _heights_at)
    # a point moved onto its projection projects onto itself (the surface is fixed)
    again, _ = blended_moves_at(*args, query + moves, a._fits, _heights_at)
    assert np.abs(again).max() < 0.05 * np.abs(moves).max()


def test_split_and_its_checks():
    mask = held_out_split(100, 0.1, 0)
    assert mask.sum() == 10
    np.testing.assert_array_equal(mask, held_out_split(100, 0.1, 0))
    assert held_out_split(5, 0.01, 0).sum() == 1
    for bad in (0.0, 1.0, -0.5, "0.1"):
        with pytest.raises(ValueError, match="fraction"):
            held_out_split(100, bad, 0)


def test_sizes_scored_on_the_same_held_out_points_then_refitted():
    _, noisy = _paraboloid(400, seed=4)
    sm = LocalTPSSmoother(blend=True, random_state=0)
    fitted, scores = fit_neighbor_sizes_held_out(sm, noisy, (20, 40), fraction=0.1)
    held = held_out_split(400, 0.1, 0)
    r = reference_directions(noisy[~held], noisy[held], 40)
    for k, score in zip((20, 40), scores, strict=True):
        sub = LocalTPSSmoother(n_neighbors=round(k * 0.9), blend=True, random_state=0)
        assert score == pytest.approx(held_out_error(sub.fit(noisy[~held]), noisy[held], r))
    best = (20, 40)[int(np.argmin(scores))]
    assert fitted.n_neighbors == best
    ref = LocalTPSSmoother(n_neighbors=best, blend=True, random_state=0).fit(noisy)
    np.testing.assert_array_equal(fitted.smoothed_points_, ref.smoothed_points_)


def test_smoother_parameter_uses_the_held_out_sizes():
    _, noisy = _paraboloid(400, seed=4)
    sm = LocalTPSSmoother(
        blend=True, neighbor_sizes=(40, 20), neighbor_selection="held_out", random_state=0
    ).fit(noisy)
    fitted, scores = fit_neighbor_sizes_held_out(
        LocalTPSSmoother(blend=True, random_state=0), noisy, (20, 40), fraction=0.1
    )
    assert sm.n_neighbors_ == fitted.n_neighbors
    assert sm.neighbor_scores_ == dict(zip((20, 40), scores.tolist(), strict=True))
    np.testing.assert_array_equal(sm.smoothed_points_, fitted.smoothed_points_)


def test_held_out_sizes_refuse_the_degree_average():
    _, noisy = _paraboloid(200)
    sm = LocalTPSSmoother(degree="average", neighbor_sizes=(20, 30), neighbor_selection="held_out")
    with pytest.raises(ValueError, match="degree='average'"):
        sm.fit(noisy)


@pytest.mark.parametrize("given", [False, True])
def test_moves_do_not_depend_on_the_query_chunks(monkeypatch, given):
    _, noisy = _paraboloid(300, seed=7)
    held = held_out_split(300, 0.1, 1)
    sm = LocalTPSSmoother(n_neighbors=20, blend=True, random_state=0).fit(noisy[~held])
    r = reference_directions(noisy[~held], noisy[held], 30) if given else None
    kept = sm._pass
    args = (kept.frames, kept.selection, sm._data_scaled, noisy[held], sm._fits, _heights_at, r)
    whole = blended_moves_at(*args)
    monkeypatch.setattr(_held_out, "QUERY_CHUNK", 7)
    chunked = blended_moves_at(*args)
    np.testing.assert_array_equal(whole[1], chunked[1])
    np.testing.assert_allclose(whole[0], chunked[0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("scale", [1e200, 1e-200])
def test_held_out_selection_is_scale_equivariant_at_extreme_spans(scale):
    # the reference directions' k-d tree ran in world units: at a span of
    # 1e200 its distances overflowed and it returned missing neighbours (an
    # IndexError); in normalized coordinates the choice and the output scale
    rng = np.random.default_rng(0)
    t = rng.uniform(size=(800, 2))
    P = np.c_[t, 0.2 * np.sin(4 * t[:, 0]) + 0.01 * rng.normal(size=800)]
    kw = dict(n_neighbors=20, random_state=0, neighbor_selection="held_out")
    ref = LocalTPSSmoother(neighbor_sizes=(20, 40), **kw).fit(P)
    big = LocalTPSSmoother(neighbor_sizes=(20, 40), **kw).fit(P * scale)
    assert big.n_neighbors_ == ref.n_neighbors_
    np.testing.assert_allclose(big.transform(P * scale) / scale, ref.transform(P), atol=1e-12)
