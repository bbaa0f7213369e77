"""The ``skrbf`` command line (also ``python -m skrbf``).

- ``skrbf paper [OUTDIR]`` reproduces the study of Liew, Ramli & Majid
  (2016) on the bundled Stanford bunny: tables of training error and
  bootstrap leave-one-out error against rho per noise level, h values, the
  chosen rho, and the figures.
- ``skrbf smooth IN OUT`` smooths a point cloud (``.xyz`` or ``.ply``) with
  local thin plate splines.
- ``skrbf demo`` fits one noisy surface for several rho.
"""

import argparse
import sys
import time
import warnings

__all__ = ["main"]


def _demo_command(args):
    import numpy as np

    from skrbf import ThinPlateSplineRegressor

    rng = np.random.default_rng(args.seed)
    X = rng.uniform(size=(args.n_samples, 2))
    truth = np.sin(2 * np.pi * X[:, 0]) * np.cos(np.pi * X[:, 1])
    y = truth + rng.normal(scale=args.noise, size=truth.shape)
    Xt = rng.uniform(size=(2000, 2))
    yt = np.sin(2 * np.pi * Xt[:, 0]) * np.cos(np.pi * Xt[:, 1])
    print(f"Noisy surface sin(2 pi x) cos(pi y): {args.n_samples} points, noise sd {args.noise}")
    print(f"{'rho':>10} {'training MAE':>14} {'true MAE':>10}")
    for rho in [0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0]:
        reg = ThinPlateSplineRegressor(rho=rho).fit(X, y)
        train = np.abs(reg.predict(X) - y).mean()
        true = np.abs(reg.predict(Xt) - yt).mean()
        print(f"{rho:>10g} {train:>14.4f} {true:>10.4f}")
    print("rho = 0 interpolates (zero training error); some rho > 0 is closest to the truth.")
    return 0


def _paper_command(args):
    from ._paper import StudyConfig, run_study, write_outputs

    t0 = time.perf_counter()
    readings = ["sample", "all"] if args.neighbours == "both" else [args.neighbours]
    frames = ["model", "local"] if args.frame == "both" else [args.frame]
    levels = tuple(float(v) for v in args.noise.split(","))
    print(
        "Reproducing Liew, Ramli & Majid (2016) on the Stanford bunny "
        "(Stanford 3D Scanning Repository)"
    )
    for frame in frames:
        for reading in readings:
            cfg = StudyConfig(
                n_points=args.points,
                n_neighbors=args.neighbors,
                n_bootstraps=args.bootstraps,
                noise_levels=levels,
                neighbours=reading,
                frame=frame,
                seed=args.seed,
            )
            print(
                f"- {cfg.n_points} points, k = {cfg.n_neighbors} neighbours among "
                f"{'the selected points' if reading == 'sample' else 'all vertices'}, "
                f"{'model coordinates' if frame == 'model' else 'local frames'}, "
                f"B = {cfg.n_bootstraps}:",
                flush=True,
            )
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                results = run_study(cfg, progress=lambda m: print(m, flush=True))
            for w in caught:
                print(f"  warning: {w.message}")
            outdir = f"{args.outdir}/{frame}-{reading}"
            files = write_outputs(results, outdir, progress=print)
            _print_summary(results)
            print(f"  wrote {len(files)} files to {outdir}/ ({time.perf_counter() - t0:.1f} s)")
    return 0


def _print_summary(results):
    lv0 = results["levels"][0]
    g0 = lv0["grids"]["paper"]
    header = "  rho       " + "".join(f"  noise {lv['level']:<13}" for lv in results["levels"])
    print(header)
    print("            " + "  train     Eq. 7   " * len(results["levels"]))
    for j, rho in enumerate(g0["rhos"]):
        row = f"  {rho:<9.3g} "
        for lv in results["levels"]:
            g = lv["grids"]["paper"]
            mark = "*" if j == g["chosen_index"] else " "
            h = lv["h_all"]
            row += f"  {g['training_error'][j] / h:7.4f} {g['bootstrap_loo_error'][j] / h:7.4f}"
            row += mark
        print(row)
    print("  (errors in units of h; * marks the chosen rho)")


def _smooth_command(args):
    import numpy as np

    from skrbf.surface import LocalTPSSmoother, read_point_cloud, write_point_cloud

    t0 = time.perf_counter()
    points = read_point_cloud(args.input)
    smoother = LocalTPSSmoother(
        n_neighbors=args.neighbors,
        degree=args.degree if args.degree == "auto" else int(args.degree),
        selection=args.selection,
        criterion=args.criterion,
        n_bootstraps=args.bootstraps,
        n_passes=args.iterations if args.iterations == "auto" else int(args.iterations),
        random_state=args.seed,
        verbose=args.verbose,
    )
    out = smoother.fit_transform(points)
    write_point_cloud(args.output, out, normals=smoother.normals_ if args.normals else None)
    moved = np.sqrt(((out - points) ** 2).sum(axis=1))
    rho, degree = smoother.rho_, smoother.degree_
    rho_text = f"{rho:g}" if np.ndim(rho) == 0 else f"median {np.median(rho):g}"
    degree_text = f"{degree}" if np.ndim(degree) == 0 else "per point"
    print(
        f"Smoothed {points.shape[0]} points from {args.input} with k = {args.neighbors}, "
        f"{args.selection} {args.criterion} selection: degree {degree_text}, "
        f"rho {rho_text}, {smoother.n_passes_} pass(es); mean displacement "
        f"{moved.mean():.4g} (max {moved.max():.4g}); wrote {args.output} "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    return 0


def main(argv=None):
    """Entry point of the ``skrbf`` console script.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status.
    """
    parser = argparse.ArgumentParser(
        prog="skrbf", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)

    paper = sub.add_parser("paper", help="reproduce the paper's study on the bunny")
    paper.add_argument(
        "outdir",
        nargs="?",
        default="skrbf-paper-output",
        help="output folder (default: skrbf-paper-output)",
    )
    paper.add_argument("--points", type=int, default=200)
    paper.add_argument("--neighbors", type=int, default=50)
    paper.add_argument("--bootstraps", type=int, default=50)
    paper.add_argument(
        "--noise", default="0,0.25,0.5,1.0", help="noise levels in units of h, comma-separated"
    )
    paper.add_argument(
        "--neighbours",
        choices=["sample", "all", "both"],
        default="both",
        help="take the k neighbours among the selected points (the paper), "
        "among all vertices, or both (default)",
    )
    paper.add_argument(
        "--frame",
        choices=["model", "local", "both"],
        default="model",
        help="z = f(x, y) in model coordinates (the paper) or local frames",
    )
    paper.add_argument("--seed", type=int, default=0)
    paper.set_defaults(func=_paper_command)

    smooth = sub.add_parser("smooth", help="smooth a point cloud (.xyz or .ply)")
    smooth.add_argument("input")
    smooth.add_argument("output")
    smooth.add_argument("--neighbors", type=int, default=50)
    smooth.add_argument("--degree", choices=["1", "2", "auto"], default="auto")
    smooth.add_argument("--selection", choices=["pooled", "local"], default="pooled")
    smooth.add_argument("--criterion", choices=["bootstrap_loo", "loo", "gcv"], default="loo")
    smooth.add_argument("--bootstraps", type=int, default=50)
    smooth.add_argument("--iterations", default="auto", help="passes (int) or auto")
    smooth.add_argument("--normals", action="store_true", help="also write normals")
    smooth.add_argument("--seed", type=int, default=0)
    smooth.add_argument("--verbose", "-v", action="count", default=0)
    smooth.set_defaults(func=_smooth_command)

    demo = sub.add_parser("demo", help="fit a noisy surface for several rho")
    demo.add_argument("--n-samples", type=int, default=300)
    demo.add_argument("--noise", type=float, default=0.1)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=_demo_command)

    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
