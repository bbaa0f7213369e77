"""Where the time of a LocalTPSSmoother fit goes, per phase, and what its variants give.

For each noise level of the whole bunny (Gaussian, per coordinate, in units
of h, the clean bunny's mean nearest-neighbor distance) and each variant
(``--variants``: ``default`` or comma-free keyword sets such as
``refine=planes`` or ``refine=planes;blend=True``), the variants run
alternately in this process, ``--repeats`` rounds, each one fit of
``LocalTPSSmoother(50, random_state=0, **variant)``. Printed per fit: the
surface-distance ratio (mean distance of the smoothed points to the clean
mesh over the noisy input's), the wall and CPU seconds (all threads,
``time.process_time``; and of the calling thread alone, ``time.thread_time``:
the work no other thread shared) of the fit and of its phases -- ``frames``
(neighborhoods, PCA frames, orientation), ``select`` (the criterion curves
and the choice of degree and rho), ``fits`` (the local fits at the chosen
rho), ``planes`` (the smoothing of a pass before the last by
``refine="planes"``'s blended planes or ``"subset"``'s covering fits),
``outliers`` (the outlier scores) -- what was chosen, and the 1-minute load
average after the fit. Then each variant's mean CPU time and its ratio to
the first variant's.

``--baseline DIR:PACKAGE`` imports another copy of skrbf under the name
``PACKAGE`` from ``DIR`` (e.g. ``git archive main skrbf`` unpacked into
``/tmp/old`` and renamed ``skrbf_old``: ``--baseline /tmp/old:skrbf_old``);
a variant written ``base:SPEC`` (``base:default``) runs with its
``LocalTPSSmoother``, so an old and a new version alternate in one process
(the package uses relative imports only, so the copy is self-contained).

``--threads 1`` runs under ``threadpool_limits(1)`` (one thread for BLAS
and skrbf's own work); ``--profile`` prints the cProfile (CPU-time timer)
top functions of each variant's first fit.

``--shapes torus,cap,uneven`` runs those clouds of
``benchmarks/_surface_peers.py`` (20,000 points, their exact surface
distances) at the same levels instead of the bunny. Each line also prints
``noise_estimate_`` in mean nearest-neighbor distances of the noisy cloud
(what ``n_passes="auto"`` and ``refine="auto"`` compare with 0.75 and 1.1)
and the ``refine_`` used.

Run: ``python benchmarks/bench_surface_speed.py [--levels 0.5,2]
[--variants default,refine=planes] [--repeats 2] [--threads 1] [--profile]
[--shapes torus,cap,uneven] [--baseline DIR:PACKAGE --variants base:default,default]``
"""

import argparse
import contextlib
import cProfile
import importlib
import os
import pstats
import sys
import time

import numpy as np
from _surface_peers import clouds
from threadpoolctl import threadpool_limits

from skrbf._core._spacing import mean_nn_distance
from skrbf.surface import LocalTPSSmoother, _local

#: Phase name -> the functions of ``skrbf.surface._local`` it times.
PHASES = {
    "frames": ("build_frames",),
    "select": ("_select_pooled", "_select_local", "_select_blended"),
    "fits": ("_fit_heights",),
    "planes": ("_plane_heights", "_subset_heights"),
    "outliers": ("_outlier_scores",),
}


def _value(text):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"True": True, "False": False, "None": None}.get(text, text)


def parse_variant(spec):
    """``"default"`` -> ``{}``; ``"refine=planes;blend=True"`` -> keyword dict."""
    if spec == "default":
        return {}
    items = (item.split("=", 1) for item in spec.split(";") if item)
    return {key.strip(): _value(value.strip()) for key, value in items}


def baseline_modules(spec):
    """``"DIR:PACKAGE"`` -> ``(LocalTPSSmoother, its _local module)`` of that copy."""
    path, _, package = spec.rpartition(":")
    sys.path.insert(0, path)
    local = importlib.import_module(f"{package}.surface._local")
    return local.LocalTPSSmoother, local


@contextlib.contextmanager
def phase_timers(totals, local=_local):
    """Accumulate wall and CPU seconds of each phase's functions into ``totals``."""
    originals = {}

    def timed(name, fn):
        def run(*args, **kwargs):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                wall, cpu = totals.get(name, (0.0, 0.0))
                totals[name] = (
                    wall + time.perf_counter() - t0,
                    cpu + time.process_time() - c0,
                )

        return run

    for phase, names in PHASES.items():
        for name in names:
            originals[name] = getattr(local, name)
            setattr(local, name, timed(phase, originals[name]))
    try:
        yield totals
    finally:
        for name, fn in originals.items():
            setattr(local, name, fn)


def one_fit(noisy, params, profile=False, modules=(LocalTPSSmoother, _local)):
    """One timed fit: ``(smoother, wall, cpu, main, phases, profiler or None)``.

    ``main``: the CPU seconds of this (the calling) thread alone, i.e. the
    work that the other threads did not share. ``modules``: the smoother
    class and its ``_local`` module (:func:`baseline_modules`).
    """
    cls, local = modules
    smoother = cls(50, random_state=0, **params)
    prof = cProfile.Profile(time.process_time) if profile else None
    with phase_timers({}, local) as phases:
        t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
        if prof is not None:
            prof.enable()
        smoother.fit(noisy)
        if prof is not None:
            prof.disable()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        main = time.thread_time() - m0
    return smoother, wall, cpu, main, dict(phases), prof


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--levels", default="0.5,2")
    parser.add_argument("--variants", default="default,refine=planes")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--threads", type=int, default=None, help="threadpool_limits(N)")
    parser.add_argument("--profile", action="store_true", help="cProfile of the first fits")
    parser.add_argument("--shapes", default=None, help="e.g. torus,cap,uneven instead of the bunny")
    parser.add_argument("--baseline", default=None, help="DIR:PACKAGE for base:SPEC variants")
    args = parser.parse_args(argv)
    base = baseline_modules(args.baseline) if args.baseline else None
    levels = [float(v) for v in args.levels.split(",")]
    if args.shapes:
        todo = clouds([], args.shapes.split(","), levels, 20000)
    else:
        todo = clouds(levels, ["bunny"], [], 0)
    variants = args.variants.split(",")
    limit = threadpool_limits(args.threads) if args.threads else contextlib.nullcontext()
    times = {}  # (cloud, variant) -> [(wall, cpu), ...]
    with limit:
        for cloud in todo:
            noisy = cloud.noisy
            spacing = mean_nn_distance(noisy)
            for r in range(args.repeats):
                for spec in variants:
                    modules = (LocalTPSSmoother, _local)
                    params = spec
                    if spec.startswith("base:"):
                        if base is None:
                            parser.error(f"variant {spec!r} needs --baseline DIR:PACKAGE")
                        modules, params = base, spec[len("base:") :]
                    sm, wall, cpu, main, phases, prof = one_fit(
                        noisy, parse_variant(params), args.profile and r == 0, modules
                    )
                    ratio = cloud.surface_distance(sm.smoothed_points_).mean() / cloud.base_surface
                    times.setdefault((cloud.name, spec), []).append((wall, cpu))
                    parts = " ".join(
                        f"{k} {w:.2f}/{c:.2f}" for k, (w, c) in phases.items() if w or c
                    )
                    deg = "avg" if sm.estimators_ else "/".join(map(str, np.unique(sm.degree_)))
                    refine = "/".join(np.atleast_1d(getattr(sm, "refine_", sm.refine)))
                    print(
                        f"{cloud.name}  {spec:<24} ratio {ratio:.4f}  wall {wall:6.2f} s  "
                        f"CPU {cpu:6.2f} s (main thread {main:5.2f})  [{parts}]  "
                        f"d{deg} p{sm.n_passes_} "
                        f"r{np.median(sm.rho_):.3g}  noise {sm.noise_estimate_ / spacing:.3f} h "
                        f"{refine}  load {os.getloadavg()[0]:.1f}",
                        flush=True,
                    )
                    if prof is not None:
                        pstats.Stats(prof).sort_stats("tottime").print_stats(15)
    print("(phases: wall/CPU s; CPU: all threads)")
    print("minima over the repeats; ratio: the first variant's over this one's")
    for (name, spec), runs in times.items():
        wall, cpu = np.min(runs, axis=0)
        ref_wall, ref_cpu = np.min(times[name, variants[0]], axis=0)
        print(
            f"{name}  {spec:<24} wall {wall:6.2f} s  CPU {cpu:6.2f} s  "
            f"ratio wall {ref_wall / wall:.2f}x  CPU {ref_cpu / cpu:.2f}x"
        )


if __name__ == "__main__":
    main()
