"""Smoothing the whole noisy bunny: skrbf vs jet smoothing and friends.

For noise levels 0.25, 0.5, 1 and 2 (Gaussian, per coordinate, in units of
h, the clean bunny's mean nearest-neighbor distance): the mean distance of
the smoothed points to the clean mesh surface as a ratio to the noisy
input's (lower is better), and the wall time, for

- skrbf's LocalTPSSmoother with (degree, rho) chosen automatically (no
  ground truth), for each criterion, and with ``degree="average"``;
- CGAL's ``jet_smooth_point_set`` with k = 50 (if the ``cgal`` package is
  installed);
- a local plane (PCA) projection with k = 50;
- fixed-rho local TPS (degree 2, rho = 3, one pass);
- ``blend=True``: every local fit evaluated at all of its members, the
  estimates combined with partition-of-unity weights, rho chosen by the
  blended output's exact leave-one-out error.

Run: ``python benchmarks/bench_surface.py [--levels 0.25,0.5,1,2]
[--methods auto_bootstrap_loo,auto_loo,average,fixed,blend,jet,plane]``

``python benchmarks/bench_surface.py --peers [options]``: skrbf's default
beside MeshLab APSS/RIMLS, CGAL jet/bilateral and Open3D's filters, each
tuned with the ground truth (benchmarks/_surface_peers.py; ``--peers
--help`` lists its options).
"""

import argparse
import sys
import time

import numpy as np

from skrbf.datasets import add_noise, load_bunny
from skrbf.surface import LocalTPSSmoother, distance_to_mesh
from skrbf.surface._frames import local_frames, neighborhoods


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
    args = parser.parse_args(argv)
    chosen = set(args.methods.split(","))
    bunny = load_bunny()
    V, F = bunny.vertices, bunny.faces
    levels = [float(v) for v in args.levels.split(",")]
    methods = {
        f"skrbf auto ({c})": (lambda P, c=c: LocalTPSSmoother(50, criterion=c, random_state=0))
        for c in args.criteria.split(",")
        if f"auto_{c}" in chosen
    }
    if "average" in chosen:
        methods["skrbf degree='average' (loo)"] = lambda P: LocalTPSSmoother(
            50, degree="average", random_state=0
        )
    if "fixed" in chosen:
        methods["skrbf fixed degree 2, rho 3"] = lambda P: LocalTPSSmoother(
            50, rhos=[3.0], degree=2, criterion="loo", n_passes=1, random_state=0
        )
    if "blend" in chosen:
        methods["skrbf blend=True (loo)"] = lambda P: LocalTPSSmoother(
            50, blend=True, random_state=0
        )
    print(f"{'method':<34}" + "".join(f"{'level ' + str(lv):>16}" for lv in levels))
    rows = {}
    for lv in levels:
        noisy = add_noise(V, lv, random_state=0)
        base = distance_to_mesh(noisy, V, F).mean()
        for name, make in methods.items():
            t0 = time.perf_counter()
            smoother = make(noisy)
            out = smoother.fit_transform(noisy)
            dt = time.perf_counter() - t0
            ratio = distance_to_mesh(out, V, F).mean() / base
            deg = "avg" if smoother.estimators_ else "/".join(map(str, np.unique(smoother.degree_)))
            rho = "" if smoother.estimators_ else f" r{np.median(smoother.rho_):.3g}"
            detail = f"d{deg} p{smoother.n_passes_}{rho}"
            rows.setdefault(name, []).append(f"{ratio:6.3f} {dt:4.0f}s {detail}")
        if "jet" in chosen:
            t0 = time.perf_counter()
            jet = cgal_jet(noisy, 50)
            dt = time.perf_counter() - t0
            rows.setdefault("CGAL jet_smooth_point_set k=50", []).append(
                "not installed"
                if jet is None
                else f"{distance_to_mesh(jet, V, F).mean() / base:6.3f} {dt:4.0f}s"
            )
        if "plane" in chosen:
            t0 = time.perf_counter()
            plane = pca_plane(noisy, 50)
            dt = time.perf_counter() - t0
            rows.setdefault("PCA plane projection k=50", []).append(
                f"{distance_to_mesh(plane, V, F).mean() / base:6.3f} {dt:4.0f}s"
            )
        print(f"level {lv} done", flush=True)
    for name, cells in rows.items():
        print(f"{name:<34}" + "".join(f"{c:>22}" for c in cells))
    print("(ratio of mean distance to the clean surface, smoothed / noisy; wall time)")


if __name__ == "__main__":
    main()
