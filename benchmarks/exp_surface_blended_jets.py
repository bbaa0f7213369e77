"""Blended least-squares jets: large neighborhoods at the cost of a polynomial fit.

A prototype for the lever "larger neighborhoods" (the smooth shapes'
accuracy is limited by the neighborhood size, roughly as ``1 / sqrt(K)``,
and a local thin plate spline of ``K`` points costs ``K**3``): every
``K``-neighborhood gets the least-squares plane or quadric of its heights in
its PCA frame (the thin plate spline's limit at infinite rho, ``O(K)`` per
neighborhood), evaluated at all of its members and blended with the
smoother's partition-of-unity weights, exactly as
``LocalTPSSmoother(blend=True)`` blends its fits. Everything is chosen
without the ground truth:

- the degree (1 or 2) by the exact leave-one-out error of the *blended*
  output (each point left out of every fit that holds it: ``loo = w - (w -
  fit) / (1 - h)`` per fit, blended; the criterion of ``blend=True``), over
  all points;
- a second pass when the noise estimate from that criterion exceeds 0.75
  point spacings (frames rebuilt on the first pass's output, the original
  points fitted again), as ``n_passes="auto"``;
- ``K`` among ``--ks`` by that criterion (``crit``) and, separately, by the
  error of held-out points (``held``: 10% of the points left out of
  everything, the fits made on the rest with ``0.9 K`` neighbors, each
  held-out point's distance to their blended surface along the PCA normal of
  its ``max(ks)`` nearest kept points, as ``neighbor_selection="held_out"``);
- with ``--tps-ks``, the held-out error of ``LocalTPSSmoother(blend=True)``
  at those sizes too (the same points and directions, those of the largest
  size of either kind), and the candidate of either kind with the smallest.

Printed per cloud and ``K``: the surface-distance ratio, RMS distance (h),
vertex-distance ratio (ground truth, for reference), the time, the chosen
degree and passes, the criterion and the held-out error; then the ``K``
each selection picks.

Run: ``nice -n 10 python benchmarks/exp_surface_blended_jets.py --clouds
torus:1,cap:1,uneven:1,bunny:2 --ks 50,100,200,400``.
"""

import argparse
import time
from types import SimpleNamespace

import numpy as np
from _surface_peers import cloud_from_spec

from skrbf._core._kernel import polynomial_matrix, polynomial_powers
from skrbf._core._spacing import mean_nn_distance
from skrbf.surface import LocalTPSSmoother
from skrbf.surface._frames import build_frames, local_rows
from skrbf.surface._held_out import (
    HELD_OUT_FRACTION,
    blended_moves_at,
    held_out_error,
    held_out_split,
    reference_directions,
)
from skrbf.surface._local import _AUTO_NOISE_TO_SPACING, _blend_weights

#: Neighborhoods per chunk (bounded ``(chunk, K, 6)`` temporaries).
CHUNK = 1000


def _jets(L, degree):
    """Least-squares polynomial fits of heights ``L[..., 2]`` over ``L[..., :2]``.

    Returns ``(coef, fitted, loo)``: ``(c, m)`` coefficients, the fitted
    heights ``(c, K)`` and the exact leave-one-out heights ``(c, K)``.
    """
    P = polynomial_matrix(L[:, :, :2], polynomial_powers(2, degree))  # (c, K, m)
    w = L[:, :, 2]
    G_inv = np.linalg.inv(np.swapaxes(P, 1, 2) @ P)
    coef = np.einsum("cmn,ckn,ck->cm", G_inv, P, w)
    fitted = np.einsum("ckm,cm->ck", P, coef)
    h = np.einsum("ckm,cmn,ckn->ck", P, G_inv, P)
    loo = w - (w - fitted) / (1.0 - h)
    return coef, fitted, loo


def _blended_pass(frames, X, degree):
    """One pass at one degree: ``(smoothed, criterion)`` (world units)."""
    n = X.shape[0]
    moves = {key: np.zeros((n, 3)) for key in ("fit", "loo")}
    for start in range(0, n, CHUNK):
        rows = np.arange(start, min(start + CHUNK, n))
        idx, L = local_rows(frames, X, rows)
        _, fitted, loo = _jets(L, degree)
        W = _blend_weights(L) / frames.blend_total[idx]
        normal = frames.basis[rows, 2]
        for key, heights in (("fit", fitted), ("loo", loo)):
            m = W * (heights - L[:, :, 2]) * frames.radius[rows, None]
            for c in range(3):
                moves[key][:, c] += np.bincount(
                    idx.ravel(), weights=(m * normal[:, None, c]).ravel(), minlength=n
                )
    crit = float(np.linalg.norm(moves["loo"], axis=1).mean())
    return X + moves["fit"], crit


def blended_jets(X, k):
    """Blended jets of ``k`` neighbors, degree and passes chosen by the criterion.

    Returns ``(smoothed, info)``; ``info``: degree, passes, criterion, the
    last pass's frames.
    """
    frame_points = X
    spacing = mean_nn_distance(X)
    for it in range(2):
        frames = build_frames(frame_points, X, k, member_weights=_blend_weights)
        best = min(
            ((*_blended_pass(frames, X, d), d) for d in (1, 2)), key=lambda t: t[1]
        )  # (smoothed, crit, degree)
        if it == 0:
            noise = best[1] * np.sqrt(np.pi / 2)
        if it == 1 or noise <= _AUTO_NOISE_TO_SPACING * spacing:
            break
        frame_points = best[0]
    info = {"degree": best[2], "passes": it + 1, "criterion": best[1], "frames": frames}
    return best[0], info


def held_out_jet_error(X, held, direction, k):
    """Mean distance of ``X[held]`` to the blended jets of the others, along ``direction``."""
    kept = X[~held]
    kk = max(4, round(k * (1 - HELD_OUT_FRACTION)))
    _, info = blended_jets(kept, kk)
    frames, degree = info["frames"], info["degree"]
    selection = SimpleNamespace(degree=np.full(kept.shape[0], degree))

    def fits(rows):
        # blended_moves_at reads each fit's centre and reach from its members'
        # (u, v) and hands members and kernel coefficients to heights_at: a
        # jet needs neither, so only the centre and the farthest member go
        # (the same reach; no (pairs, K, 3) gather)
        poly = np.empty((rows.size, polynomial_powers(2, degree).shape[0]))
        ends = np.empty((rows.size, 2, 3))
        for start in range(0, rows.size, CHUNK):
            _, L = local_rows(frames, kept, rows[start : start + CHUNK])
            poly[start : start + CHUNK] = _jets(L, degree)[0]
            far = ((L[:, :, :2] - L[:, :1, :2]) ** 2).sum(axis=-1).argmax(axis=1)
            ends[start : start + CHUNK, 0] = L[:, 0]
            ends[start : start + CHUNK, 1] = L[np.arange(L.shape[0]), far]
        return ends, np.zeros((rows.size, 2)), poly

    def heights_at(local, coef, poly, deg, uv):
        return np.einsum("qgm,qm->qg", polynomial_matrix(uv, polynomial_powers(2, degree)), poly)

    moves, covered = blended_moves_at(frames, selection, kept, X[held], fits, heights_at, direction)
    return float(np.linalg.norm(moves[covered], axis=1).mean())


def run(cloud, ks, held_out=True, out=print, tps_ks=()):
    """Every ``K`` of ``ks`` on ``cloud``; the ``K`` each selection picks.

    ``tps_ks``: also the held-out error of ``LocalTPSSmoother(blend=True)``
    at these sizes (the same held-out points and reference directions), and
    the candidate of either kind with the smallest held-out error.
    """
    X = cloud.noisy
    held = held_out_split(X.shape[0], HELD_OUT_FRACTION, 0)
    ref_k = max([*ks, *tps_ks])
    direction = reference_directions(X[~held], X[held], ref_k) if held_out else None
    rows = []
    for k in ks:
        t0 = time.perf_counter()
        pts, info = blended_jets(X, k)
        dt = time.perf_counter() - t0
        m = cloud.metrics(pts)
        err = held_out_jet_error(X, held, direction, k) if held_out else np.nan
        rows.append((k, info["criterion"], err, m["surface"]))
        out(
            f"{cloud.name:<24} blendjet{k:<8} {m['surface']:7.3f} {m['rms_h']:7.3f} "
            f"{m['vertex']:7.3f} {dt:8.1f}  d{info['degree']} p{info['passes']} "
            f"crit {info['criterion']:.6g} held {err:.6g}",
            flush=True,
        )
    by_crit = min(rows, key=lambda r: r[1])
    out(f"{cloud.name:<24} criterion picks K={by_crit[0]}: {by_crit[3]:.3f}", flush=True)
    if held_out:
        by_held = min(rows, key=lambda r: r[2])
        out(f"{cloud.name:<24} held-out picks K={by_held[0]}: {by_held[3]:.3f}", flush=True)
    if held_out and tps_ks:
        tps = []
        for k in tps_ks:
            kk = max(4, round(k * (1 - HELD_OUT_FRACTION)))
            t0 = time.perf_counter()
            sm = LocalTPSSmoother(n_neighbors=kk, blend=True, random_state=0).fit(X[~held])
            err = held_out_error(sm, X[held], direction)
            tps.append((k, err))
            out(
                f"{cloud.name:<24} tps{k:<13} held {err:.6g} (directions of {ref_k}; "
                f"{time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
        best = min(
            [(f"jets {r[0]}", r[2]) for r in rows] + [(f"tps {k}", e) for k, e in tps],
            key=lambda t: t[1],
        )
        out(f"{cloud.name:<24} held-out of both kinds picks {best[0]} ({best[1]:.6g})", flush=True)
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clouds", default="torus:1,cap:1,uneven:1,bunny:2")
    parser.add_argument("--ks", default="50,100,200,400")
    parser.add_argument("--shape-points", type=int, default=20000)
    parser.add_argument("--no-held-out", action="store_true")
    parser.add_argument(
        "--tps-ks", default="", help="also LocalTPSSmoother(blend=True) held-out at these sizes"
    )
    args = parser.parse_args(argv)
    ks = [int(k) for k in args.ks.split(",")]
    print(f"{'cloud':<24} {'variant':<16} {'surface':>7} {'rms/h':>7} {'vertex':>7} {'time s':>8}")
    for spec in args.clouds.split(","):
        cloud = cloud_from_spec(spec, args.shape_points)
        tps_ks = [int(k) for k in args.tps_ks.split(",")] if args.tps_ks else []
        run(cloud, ks, held_out=not args.no_held_out, tps_ks=tps_ks)
    print("(surface: mean distance to the clean surface, smoothed / noisy; rms/h in units of h;")
    print(" vertex: mean distance to each point's clean position, smoothed / noisy)")


if __name__ == "__main__":
    main()
