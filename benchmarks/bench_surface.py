"""Smoothing the whole noisy bunny: skrbf vs jet smoothing and friends.

For noise levels 0.25, 0.5, 1 and 2 (Gaussian, per coordinate, in units of
h, the clean bunny's mean nearest-neighbor distance): the mean distance of
the smoothed points to the clean mesh surface as a ratio to the noisy
input's (lower is better), and the wall time, for

- skrbf's LocalTPSSmoother with ``blend=False`` (the default before
  ``blend="bands"``) and (degree, rho) chosen automatically (no ground
  truth), for each criterion, and with ``degree="average"``;
- CGAL's ``jet_smooth_point_set`` with k = 50 (if the ``cgal`` package is
  installed);
- a local plane (PCA) projection with k = 50;
- fixed-rho local TPS (degree 2, rho = 3, one pass);
- ``blend=True``: every local fit evaluated at all of its members, the
  estimates combined with partition-of-unity weights, rho chosen by the
  blended output's exact leave-one-out error.
- (not run by default) ``blend30_auto``: ``blend=True, n_neighbors=30,
  blend_power="auto"``; ``blend_sizes_auto``: ``blend=True,
  blend_power="auto", neighbor_sizes=(30, 50, 100),
  neighbor_selection="auto"`` (one fit per size, and at high noise one more
  per size on held-out points); ``blend_gate``: ``blend="auto"`` (the
  first pass's noise estimate chooses ``blend30_auto``'s setting at most
  0.75 spacings, the default above); ``blend_held_out``: ``blend="held_out"``
  (the same two settings, the one nearer 10% held-out points kept);
  ``blend_bands``: ``blend="bands"``, the default (at most 0.75 spacings
  of estimated noise ``blend=True, blend_power="auto"`` with 30, 50 or
  (when 50 beat 30) 100 neighbours by the blended criterion, up to 1.1
  spacings
  ``blend="held_out"``'s choice, above ``blend=False``).

Run: ``python benchmarks/bench_surface.py [--levels 0.25,0.5,1,2]
[--methods auto_bootstrap_loo,auto_loo,average,fixed,blend,jet,plane]``

Times are wall seconds, CPU seconds of all threads (on a machine shared
with other work the CPU time is close to the wall time the run would take
alone, single-threaded) and, with ``plane`` among the methods, the ratio of
the CPU time to that of the PCA plane projection timed in the same process;
the 1-minute load average is printed.

``--normals``: for the skrbf methods, the mean / median angle (degrees)
between the estimated normals and the clean mesh's vertex normals, for
``normals_`` (from the fitted gradients) and ``frame_normals_`` (PCA), and
the fraction oriented against the mesh's.

``--outliers F``: move a fraction ``F`` of the points (chosen at random;
``F = 0``: none, which prints the fraction flagged in a clean run)
along the clean mesh's normal by 6 to 20 noise standard deviations (random
sign) before smoothing, and report the detection and false-positive rates
of ``outlier_mask_`` (``outlier_threshold`` 3 and 4); the surface distance
is then over the other points.

``python benchmarks/bench_surface.py --peers [options]``: skrbf's default
beside MeshLab APSS/RIMLS, CGAL jet/bilateral and Open3D's filters, each
tuned with the ground truth (benchmarks/_surface_peers.py; ``--peers
--help`` lists its options).
"""

import argparse
import os
import sys
import time

import numpy as np

from skrbf._core._spacing import mean_nn_distance
from skrbf.datasets import add_noise, load_bunny
from skrbf.surface import LocalTPSSmoother, distance_to_mesh
from skrbf.surface._frames import local_frames, neighborhoods
from skrbf.surface._metrics import normal_angle_error, vertex_normals


def cgal_jet(points, k):
    try:
        from CGAL.CGAL_Point_set_3 import Point_set_3
        from CGAL.CGAL_Point_set_processing_3 import jet_smooth_point_set
    except ImportError:
        return None
    ps = Point_set_3()
    ps.insert_range(np.ascontiguousarray(points, dtype=float).ravel())
    jet_smooth_point_set(ps, k)
    return np.array([(q.x(), q.y(), q.z()) for q in (ps.point(i) for i in range(ps.size()))])


def pca_plane(points, k):
    idx, _ = neighborhoods(points, k)
    origin, basis, _ = local_frames(points, idx)
    n = basis[:, 2]
    return points - np.einsum("ij,ij->i", points - origin, n)[:, None] * n


def _timed(timings, name, run, *args):
    """``run(*args)``; its wall and CPU (all threads) times in ``timings[name]``."""
    t0, c0 = time.perf_counter(), time.process_time()
    result = run(*args)
    timings[name] = (time.perf_counter() - t0, time.process_time() - c0)
    return result


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--peers" in argv:  # the tuned classical peers beside skrbf's default
        from _surface_peers import main as peers_main

        return peers_main([a for a in argv if a != "--peers"])
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--levels", default="0.25,0.5,1,2")
    parser.add_argument("--criteria", default="bootstrap_loo,loo")
    parser.add_argument(
        "--methods",
        default="auto_bootstrap_loo,auto_loo,average,fixed,blend,jet,plane",
        help="comma-separated subset of the methods to run",
    )
    parser.add_argument("--normals", action="store_true", help="normal angle errors")
    parser.add_argument(
        "--outliers", type=float, default=None, help="fraction of outliers (0: none injected)"
    )
    args = parser.parse_args(argv)
    chosen = set(args.methods.split(","))
    bunny = load_bunny()
    V, F = bunny.vertices, bunny.faces
    levels = [float(v) for v in args.levels.split(",")]
    methods = {
        f"skrbf auto ({c})": (
            lambda P, c=c: LocalTPSSmoother(50, criterion=c, blend=False, random_state=0)
        )
        for c in args.criteria.split(",")
        if f"auto_{c}" in chosen
    }
    if "average" in chosen:
        methods["skrbf degree='average' (loo)"] = lambda P: LocalTPSSmoother(
            50, degree="average", blend=False, random_state=0
        )
    if "fixed" in chosen:
        methods["skrbf fixed degree 2, rho 3"] = lambda P: LocalTPSSmoother(
            50, rhos=[3.0], degree=2, criterion="loo", n_passes=1, blend=False, random_state=0
        )
    if "blend" in chosen:
        methods["skrbf blend=True (loo)"] = lambda P: LocalTPSSmoother(
            50, blend=True, random_state=0
        )
    if "blend30_auto" in chosen:
        methods["skrbf blend k30 power auto"] = lambda P: LocalTPSSmoother(
            30, blend=True, blend_power="auto", random_state=0
        )
    if "blend_gate" in chosen:
        methods["skrbf blend='auto' (gate)"] = lambda P: LocalTPSSmoother(
            blend="auto", random_state=0
        )
    if "blend_held_out" in chosen:
        methods["skrbf blend='held_out'"] = lambda P: LocalTPSSmoother(
            blend="held_out", random_state=0
        )
    if "blend_bands" in chosen:
        methods["skrbf blend='bands'"] = lambda P: LocalTPSSmoother(blend="bands", random_state=0)
    if "blend_sizes_auto" in chosen:
        methods["skrbf blend sizes+power auto"] = lambda P: LocalTPSSmoother(
            blend=True,
            blend_power="auto",
            neighbor_sizes=(30, 50, 100),
            neighbor_selection="auto",
            random_state=0,
        )
    ref_normals = vertex_normals(V, F)
    in_mesh = np.linalg.norm(ref_normals, axis=1) > 0  # vertices of some face
    h = mean_nn_distance(V)
    rng = np.random.default_rng(0)
    rows, normal_rows, outlier_rows = {}, {}, {}
    for lv in levels:
        noisy = add_noise(V, lv, random_state=0)
        keep = np.ones(len(V), dtype=bool)
        if args.outliers:  # None or 0: none injected
            out = rng.choice(np.flatnonzero(in_mesh), int(args.outliers * len(V)), replace=False)
            amount = rng.choice([-1.0, 1.0], out.size) * rng.uniform(6, 20, out.size) * lv * h
            noisy[out] += ref_normals[out] * amount[:, None]
            keep[out] = False
        base = distance_to_mesh(noisy[keep], V, F).mean()
        timings = {}
        if "plane" in chosen:
            plane = _timed(timings, "plane", pca_plane, noisy, 50)
        for name, make in methods.items():
            smoother = make(noisy)
            out_pts = _timed(timings, name, smoother.fit_transform, noisy)
            ratio = distance_to_mesh(out_pts[keep], V, F).mean() / base
            deg = "avg" if smoother.estimators_ else "/".join(map(str, np.unique(smoother.degree_)))
            rho = "" if smoother.estimators_ else f" r{np.median(smoother.rho_):.3g}"
            kind = f"k{smoother.n_neighbors_}{'b' if smoother.blend_ is True else ''} "
            detail = f"{kind}d{deg} p{smoother.n_passes_}{rho}"
            rows.setdefault(name, []).append((ratio, name, detail))
            if args.normals:
                cells = []
                for nrm in (smoother.normals_, smoother.frame_normals_):
                    ok = in_mesh & keep
                    angle, flipped = normal_angle_error(nrm[ok], ref_normals[ok])
                    cells.append(f"{angle.mean():5.2f}/{np.median(angle):5.2f}/{flipped:.3f}")
                normal_rows.setdefault(name, []).append(" ".join(cells))
            if args.outliers is not None:
                truth = ~keep
                score = smoother.outlier_score_
                detected = [(score[truth] > t).mean() if truth.any() else np.nan for t in (3, 4)]
                cells = [
                    f"{d:.3f}/{(score[~truth] > t).mean():.4f}"
                    for d, t in zip(detected, (3.0, 4.0), strict=True)
                ]
                outlier_rows.setdefault(name, []).append(" ".join(cells))
        if "jet" in chosen:
            jet = _timed(timings, "jet", cgal_jet, noisy, 50)
            rows.setdefault("CGAL jet_smooth_point_set k=50", []).append(
                None
                if jet is None
                else (distance_to_mesh(jet[keep], V, F).mean() / base, "jet", "")
            )
        if "plane" in chosen:
            rows.setdefault("PCA plane projection k=50", []).append(
                (distance_to_mesh(plane[keep], V, F).mean() / base, "plane", "")
            )
        for name in list(rows):
            cell = rows[name][-1]
            if cell is None or isinstance(cell, str):
                rows[name][-1] = "not installed"
                continue
            ratio, key, detail = cell
            dt, cpu = timings[key]
            rel = f" ({cpu / timings['plane'][1]:.0f}x)" if "plane" in timings else ""
            rows[name][-1] = f"{ratio:6.3f} {dt:5.1f}s {cpu:5.1f}c{rel} {detail}".rstrip()
        print(f"level {lv} done (load average {os.getloadavg()[0]:.1f})", flush=True)
    print(f"{'method':<34}" + "".join(f"{'level ' + str(lv):>34}" for lv in levels))
    for name, cells in rows.items():
        print(f"{name:<34}" + "".join(f"{c:>34}" for c in cells))
    print(
        "(ratio of mean distance to the clean surface, smoothed / noisy; wall time (s), "
        "CPU time of all threads (c) and its ratio to the PCA plane projection's; neighbours "
        "(b: blended), degree, passes, rho)"
    )
    if normal_rows:
        print("\nnormal angle error vs the clean mesh: normals_ | frame_normals_ (PCA), ")
        print("each mean/median degrees/fraction flipped")
        for name, cells in normal_rows.items():
            print(f"{name:<34}" + "".join(f"{c:>40}" for c in cells))
    if outlier_rows:
        print(f"\noutliers ({args.outliers:g} of the points): detection/false-positive rate")
        print("at outlier_threshold 3 | 4")
        for name, cells in outlier_rows.items():
            print(f"{name:<34}" + "".join(f"{c:>30}" for c in cells))


if __name__ == "__main__":
    main()
