"""Peak memory and CPU time of LocalTPSSmoother on large synthetic clouds.

One fit of ``LocalTPSSmoother(50, random_state=0)`` on a noisy torus
(:func:`skrbf.datasets.make_surface_cloud`, Gaussian noise of ``--noise``
mean nearest-neighbor distances per coordinate) of ``--points`` points, in
this process: the peak resident set size before the fit (interpreter, data)
and after it (``resource.getrusage``, so run one size per process), their
difference per point, and the CPU seconds of all threads
(``time.process_time``). With ``--plane`` the PCA plane projection (k = 50)
of ``bench_surface.py`` is timed first in the same process, and the fit's
CPU time is also given as a ratio to it (it holds the ``(n, 50)``
neighborhoods, so use it only where those fit in memory).

Run: ``python benchmarks/bench_surface_scale.py --points 1000000 [--noise 0.5]
[--shape torus] [--plane] [--fit-args "n_passes=1"]``
"""

import argparse
import resource
import sys
import time

from skrbf.datasets import add_noise, make_surface_cloud
from skrbf.surface import LocalTPSSmoother


def peak_rss_mib():
    """Peak resident set size of this process so far, MiB (Linux: ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--noise", type=float, default=0.5)
    parser.add_argument("--shape", default="torus")
    parser.add_argument("--plane", action="store_true", help="time the PCA plane projection")
    parser.add_argument(
        "--fit-args", default="", help='extra LocalTPSSmoother arguments, e.g. "n_passes=1"'
    )
    args = parser.parse_args(argv)
    extra = {}
    for item in filter(None, args.fit_args.split(",")):
        key, value = item.split("=")
        extra[key.strip()] = int(value) if value.strip().lstrip("-").isdigit() else value.strip()
    cloud = make_surface_cloud(args.shape, args.points, random_state=0)
    noisy = add_noise(cloud.points, args.noise, random_state=1)
    del cloud
    plane_cpu = None
    if args.plane:
        sys.path.insert(0, __file__.rsplit("/", 1)[0])
        from bench_surface import pca_plane

        c0 = time.process_time()
        pca_plane(noisy, 50)
        plane_cpu = time.process_time() - c0
    before = peak_rss_mib()
    smoother = LocalTPSSmoother(50, random_state=0, **extra)
    t0, c0 = time.perf_counter(), time.process_time()
    smoother.fit(noisy)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    after = peak_rss_mib()
    per_point = (after - before) * 2**20 / args.points
    line = (
        f"{args.shape} n={args.points:,} noise={args.noise} h: peak RSS {after:,.0f} MiB, "
        f"before the fit {before:,.0f} MiB, {per_point:,.0f} bytes per point; "
        f"CPU {cpu:.1f} s, wall {wall:.1f} s, passes {smoother.n_passes_}, "
        f"degree {smoother.degree_[0]}, rho {smoother.rho_[0]:g}"
    )
    if plane_cpu is not None:
        line += f"; plane projection CPU {plane_cpu:.2f} s, ratio {cpu / plane_cpu:.1f}x"
    print(line, flush=True)


if __name__ == "__main__":
    main()
