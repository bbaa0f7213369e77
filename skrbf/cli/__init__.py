"""The ``skrbf`` command line (also ``python -m skrbf``).

- ``skrbf paper [OUTDIR]`` reproduces the study of Liew, Ramli & Majid
  (2016) on the bundled Stanford bunny: tables of training error and
  bootstrap leave-one-out error against rho per noise level, h values, the
  chosen rho, and the figures.
- ``skrbf smooth IN OUT`` smooths a point cloud (``.xyz`` or ``.ply``) with
  local thin plate splines.
- ``skrbf demo`` fits one noisy surface for several rho.

Exit status: 0 on success; 2 with one line ``skrbf: error: ...`` on stderr
for a bad option, an unreadable or malformed input, an output that cannot be
written (files are written atomically: a failed write leaves the old file);
130 when interrupted. A Python traceback means a bug in skrbf.
"""

import argparse
import contextlib
import math
import os
import re
import sys
import tempfile
import time
import warnings
from pathlib import Path

from ._progress import Progress

__all__ = ["main"]


def _demo_command(args, progress):
    import numpy as np

    from skrbf import ThinPlateSplineRegressor

    if not (np.isfinite(args.noise) and args.noise >= 0):
        raise UserError(f"argument --noise: must be finite and >= 0; got {args.noise}")
    if args.n_samples < 1:
        raise UserError(f"argument --n-samples: must be at least 1; got {args.n_samples}")
    rng = np.random.default_rng(args.seed)
    X = rng.uniform(size=(args.n_samples, 2))
    truth = np.sin(2 * np.pi * X[:, 0]) * np.cos(np.pi * X[:, 1])
    y = truth + rng.normal(scale=args.noise, size=truth.shape)
    Xt = rng.uniform(size=(2000, 2))
    yt = np.sin(2 * np.pi * Xt[:, 0]) * np.cos(np.pi * Xt[:, 1])
    rhos = [0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0]
    try:  # the regressor's own check of the sample (e.g. too few points for a plane)
        fits = [ThinPlateSplineRegressor(rho=rho).fit(X, y) for rho in rhos]
    except ValueError as exc:
        raise UserError(f"argument --n-samples: {_one_line(exc)}") from None
    print(f"Noisy surface sin(2 pi x) cos(pi y): {args.n_samples} points, noise sd {args.noise}")
    print(f"{'rho':>10} {'training MAE':>14} {'true MAE':>10}")
    true_errors = []
    for rho, reg in zip(rhos, fits, strict=True):
        train = np.abs(reg.predict(X) - y).mean()
        true_errors.append(np.abs(reg.predict(Xt) - yt).mean())
        print(f"{rho:>10g} {train:>14.4f} {true_errors[-1]:>10.4f}")
    best = rhos[int(np.argmin(true_errors))]
    print(
        f"rho = 0 interpolates (zero training error); rho = {best:g} is closest to the truth"
        + (" here." if best == 0 else ": smoothing helps.")
    )
    return 0


class UserError(Exception):
    """A mistake in the command line or its files: one line on stderr, exit 2."""


def _one_line(text):
    return " ".join(str(text).split())


# ------------------------------------------------------------- argument types
def _int_or_auto(text):
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer or 'auto'; got {text!r}") from None


def _seed(text):
    from ._paper import _SEED_LIMIT

    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value < _SEED_LIMIT:
        raise argparse.ArgumentTypeError(
            f"must be an integer from 0 to {_SEED_LIMIT - 1}; got {text!r}"
        ) from None
    return value


def _noise_levels(text):
    levels = []
    for part in text.split(","):
        try:
            value = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be comma-separated numbers (e.g. 0,0.5,1); {part.strip()!r} is not a number"
            ) from None
        if math.isinf(value) and part.strip().lstrip("+-").lower() not in _INF_WORDS:
            raise argparse.ArgumentTypeError(
                f"{part.strip()!r} is too large for a float (it would be read as infinity)"
            )
        levels.append(value)
    return tuple(levels)


_INF_WORDS = ("inf", "infinity")


# ---------------------------------------------------------------- file checks
def _probe_writable(folder, what):
    """Raise UserError unless a file can be created in the existing ``folder``."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".skrbf-probe-")
    except OSError as exc:
        raise UserError(f"{what}: cannot write in {str(folder)!r}: {exc.strerror}") from None
    os.close(fd)
    os.unlink(probe)


def _check_output_file(path):
    """The output point cloud: a supported suffix and a writable, existing folder."""
    from skrbf.surface._io import _check_format

    try:
        _check_format(path)
    except (ValueError, ImportError) as exc:
        raise UserError(f"output: {exc}") from None
    p = Path(path)
    if p.is_dir():
        raise UserError(f"output {path!r} is a folder, not a file")
    folder = p.parent
    if not folder.exists():
        raise UserError(f"output folder {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise UserError(f"output folder {str(folder)!r} is not a folder")
    _probe_writable(folder, f"output {path!r}")


def _check_output_folder(path, subfolders):
    """``skrbf paper``'s folder: existing and writable, or creatable."""
    p = Path(path)
    for sub in [p, *(p / s for s in subfolders)]:
        if sub.exists() and not sub.is_dir():
            raise UserError(f"output folder {str(sub)!r} exists and is not a folder")
    probe = p
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise UserError(f"cannot create output folder {path!r}: {str(probe)!r} is not a folder")
    _probe_writable(probe, f"output folder {path!r}")


def _read_input(path):
    """The points and the other vertex properties (PLY; none for .xyz) of the input."""
    from skrbf.surface import read_point_cloud
    from skrbf.surface._io import _check_format

    if not os.path.exists(path):
        raise UserError(f"input {path!r} does not exist")
    try:
        _check_format(path)
        return read_point_cloud(path, return_properties=True)
    except (ValueError, ImportError) as exc:
        raise UserError(f"input: {exc}") from None
    except OSError as exc:
        raise UserError(f"cannot read {path!r}: {exc.strerror or exc}") from None


def _text_columns(path):
    """Fields on the first data line of a text point cloud (``None`` for ``.ply``)."""
    from skrbf.surface._io import _xyz_lines

    if Path(path).suffix.lower() == ".ply":
        return None
    return len(next(_xyz_lines(path), (0, []))[1])


def _same_file(a, b):
    """Whether paths ``a`` and ``b`` name one file (``b`` need not exist)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


_CONSTRAINT = re.compile(r"^The '(\w+)' parameter of \w+ must be (.*)\. Got (.*) instead\.$", re.S)


def _check_estimator_params(estimator, options):
    """The estimator's own parameter constraints, reported with the option names."""
    from sklearn.utils._param_validation import (
        InvalidParameterError,
        validate_parameter_constraints,
    )

    try:
        validate_parameter_constraints(
            type(estimator)._parameter_constraints,
            estimator.get_params(deep=False),
            caller_name=type(estimator).__name__,
        )
    except InvalidParameterError as exc:
        m = _CONSTRAINT.match(str(exc))
        if m and m.group(1) in options:
            raise UserError(
                f"argument {options[m.group(1)]}: must be {m.group(2)}; got {m.group(3)}"
            ) from None
        raise UserError(str(exc)) from None


def _string_options(estimator_class, name):
    """The strings a parameter of an estimator takes (its ``StrOptions`` constraints)."""
    from sklearn.utils._param_validation import StrOptions

    constraints = estimator_class._parameter_constraints[name]
    return set().union(*(c.options for c in constraints if isinstance(c, StrOptions)))


def _as_options(message, options):
    """An estimator's message with ``name=value`` of its parameters as the CLI's options.

    ``selection='local'`` reads ``--selection local``; ``blend=True`` reads
    ``--blend yes`` (``_BLEND_VALUES``' words for booleans); ``n_neighbors >=
    10`` reads ``--neighbors >= 10``.
    """
    words = {v: k for k, v in _BLEND_VALUES.items() if isinstance(v, bool)}

    def option(m):
        name, value = m.group(1), m.group(2)
        if value in ("True", "False"):
            value = words[value == "True"]
        return f"{options[name]} {value.strip(chr(39))}"

    names = "|".join(re.escape(name) for name in options)
    message = re.sub(rf"\b({names}) ?(>=|<=|>|<) ", lambda m: f"{options[m[1]]} {m[2]} ", message)
    return re.sub(
        rf"\b({names})=('[^']*'|True|False|-?\d+(?:\.\d+)?(?:e[+-]?\d+)?)", option, message
    )


# ------------------------------------------------------------------- commands
_PAPER_OPTIONS = {
    "n_points": "--points",
    "n_neighbors": "--neighbors",
    "n_bootstraps": "--bootstraps",
    "noise_levels": "--noise",
    "neighbor_pool": "--neighbor-pool",
    "frame": "--frame",
    "seed": "--seed",
}


def _paper_command(args, progress):
    from ._paper import StudyConfig, check_config, run_study, write_outputs

    t0 = time.perf_counter()
    pools = ["sample", "all"] if args.neighbor_pool == "both" else [args.neighbor_pool]
    frames = ["model", "local"] if args.frame == "both" else [args.frame]
    runs = []
    for frame in frames:
        for pool in pools:
            cfg = StudyConfig(
                n_points=args.points,
                n_neighbors=args.neighbors,
                n_bootstraps=args.bootstraps,
                noise_levels=args.noise,
                neighbor_pool=pool,
                frame=frame,
                seed=args.seed,
            )
            try:
                check_config(cfg, names=_PAPER_OPTIONS)
            except ValueError as exc:
                raise UserError(_one_line(exc)) from None
            runs.append((f"{frame}-{pool}", cfg))
    _check_output_folder(args.outdir, [name for name, _ in runs])

    def out(text=""):
        progress.message(text, sys.stdout)

    out(
        "Reproducing Liew, Ramli & Majid (2016) on the Stanford bunny "
        "(Stanford 3D Scanning Repository)"
    )
    for r, (name, cfg) in enumerate(runs, start=1):
        stage = f"paper {name} ({r}/{len(runs)})"
        out(
            f"- {cfg.n_points} points, k = {cfg.n_neighbors} neighbors among "
            f"{'the selected points' if cfg.neighbor_pool == 'sample' else 'all vertices'}, "
            f"{'model coordinates' if cfg.frame == 'model' else 'local frames'}, "
            f"B = {cfg.n_bootstraps}:"
        )
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                results = run_study(
                    cfg,
                    progress=out,
                    status=lambda note, s=stage: progress.update(f"{s}: {note}"),
                )
            except ValueError as exc:  # the study's message for data it cannot use
                raise UserError(f"the study cannot run ({name}): {_one_line(exc)}") from None
        for w in caught:
            out(f"  warning: {w.message}")
        outdir = f"{args.outdir}/{name}"
        try:
            files = write_outputs(
                results,
                outdir,
                progress=out,
                status=lambda note, s=stage: progress.update(f"{s}: {note}"),
            )
        except OSError as exc:
            raise UserError(
                f"cannot write to {outdir!r}: {exc.strerror or exc} (files written earlier "
                "are complete; the one being written was left as it was)"
            ) from None
        _print_summary(results, out)
        out(f"  wrote {len(files)} files to {outdir}/ ({time.perf_counter() - t0:.1f} s)")
    return 0


def _print_summary(results, out):
    lv0 = results["levels"][0]
    g0 = lv0["grids"]["paper"]
    header = "  rho       " + "".join(f"  noise {lv['level']:<13}" for lv in results["levels"])
    out(header)
    out("            " + "  train     Eq. 7   " * len(results["levels"]))
    for j, rho in enumerate(g0["rhos"]):
        row = f"  {rho:<9.3g} "
        for lv in results["levels"]:
            g = lv["grids"]["paper"]
            mark = "*" if j == g["chosen_index"] else " "
            h = lv["h_all"]
            row += f"  {g['training_error'][j] / h:7.4f} {g['bootstrap_loo_error'][j] / h:7.4f}"
            row += mark
        out(row)
    out("  (errors in units of h; * marks the chosen rho)")


#: ``--blend``'s words for the booleans of LocalTPSSmoother's ``blend``; any other
#: word is one of its modes, passed on as it is (the smoother checks it)
_BLEND_VALUES = {"yes": True, "no": False}

_SMOOTH_OPTIONS = {
    "n_neighbors": "--neighbors",
    "degree": "--degree",
    "selection": "--selection",
    "criterion": "--criterion",
    "n_bootstraps": "--bootstraps",
    "n_passes": "--iterations",
    "refine": "--refine",
    "blend": "--blend",
    "outlier_threshold": "--outlier-threshold",
    "random_state": "--seed",
}


def _describe(value, what):
    """A chosen rho or degree in words: one value, or the median of many."""
    import numpy as np

    arr = np.asarray(value, dtype=float).reshape(-1)
    if np.unique(arr).size == 1:
        v = arr[0]
        return f"{int(v)}" if what == "degree" else f"{v:g}"
    return "per point" if what == "degree" else f"median {np.median(arr):g}"


def _smooth_command(args, progress):
    import numpy as np

    from skrbf.surface import LocalTPSSmoother, write_point_cloud

    t0 = time.perf_counter()
    # everything is checked before the smoothing starts
    _check_output_file(args.output)
    smoother = LocalTPSSmoother(
        n_neighbors=args.neighbors,
        degree=args.degree if args.degree == "auto" else int(args.degree),
        selection=args.selection,
        criterion=args.criterion,
        n_bootstraps=args.bootstraps,
        n_passes=args.iterations,
        refine=args.refine,
        random_state=args.seed,
        verbose=args.verbose,
    )
    if args.blend is not None:
        modes = _string_options(LocalTPSSmoother, "blend")
        if args.blend not in _BLEND_VALUES and args.blend not in modes:
            words = ", ".join([*_BLEND_VALUES, *sorted(modes)])
            raise UserError(f"argument --blend: must be one of {words}; got {args.blend!r}")
        smoother.set_params(blend=_BLEND_VALUES.get(args.blend, args.blend))
    if args.outlier_threshold is not None:
        if not args.remove_outliers:
            raise UserError("argument --outlier-threshold: only used with --remove-outliers")
        smoother.set_params(outlier_threshold=args.outlier_threshold)
    _check_estimator_params(smoother, _SMOOTH_OPTIONS)
    progress.update(f"reading {args.input}")
    points, properties = _read_input(args.input)
    to_ply = Path(args.output).suffix.lower() == ".ply"
    with_normals = to_ply if args.normals is None else args.normals
    columns = _text_columns(args.input)
    # x y z nx ny nz (what skrbf writes) with new normals: the old ones are replaced
    if columns is not None and columns > 3 and not (columns == 6 and with_normals):
        if _same_file(args.input, args.output):
            raise UserError(
                f"{args.input!r} has {columns} columns and only x y z are written back: "
                f"smoothing it in place would lose the other {columns - 3}; write to another file"
            )
        progress.message(
            f"skrbf: note: {args.input} has {columns} columns (first data line); only the first "
            f"three (x y z) are read, the other {columns - 3} are not written to {args.output}",
            sys.stderr,
        )
    if with_normals:  # the new normals replace the input's (stale once the points move)
        properties = {k: v for k, v in properties.items() if k not in ("nx", "ny", "nz")}
    if properties and not to_ply:
        progress.message(
            f"skrbf: note: {args.input}'s vertex properties ({', '.join(properties)}) are not "
            f"written to {args.output}: a text point cloud has x y z (and nx ny nz) only; "
            "write a .ply to keep them",
            sys.stderr,
        )
        properties = {}
    if points.shape[0] < args.neighbors:
        raise UserError(
            f"argument --neighbors: {args.neighbors} neighbors need at least as many points; "
            f"{args.input!r} has {points.shape[0]}"
        )
    stage = (
        f"smoothing {points.shape[0]} points (k = {args.neighbors}, "
        f"{args.selection} {args.criterion})"
    )
    progress.update(stage)
    if args.verbose:  # the smoother's messages: lines on stderr
        log = progress.writer()
    elif progress.enabled:  # ... or the latest of them in the progress line
        smoother.set_params(verbose=1)
        log = progress.writer(lambda line: progress.update(f"{stage}: {line.split('] ', 1)[-1]}"))
    else:
        log = None
    try:
        with contextlib.redirect_stdout(log) if log else contextlib.nullcontext():
            out = smoother.fit_transform(points)
    except ValueError as exc:  # the smoother's message for data or options it cannot smooth
        message = _as_options(_one_line(exc), _SMOOTH_OPTIONS)
        raise UserError(f"cannot smooth {args.input!r}: {message}") from None
    normals = smoother.normals_ if with_normals else None
    n_points, removed = points.shape[0], ""
    if args.remove_outliers:  # rows dropped from every column alike
        keep = ~np.asarray(smoother.outlier_mask_, dtype=bool)
        if not keep.any():
            raise UserError(
                f"--remove-outliers: every point of {args.input!r} is an outlier (outlier score "
                f"above {smoother.outlier_threshold:g}); nothing was written"
            )
        points, out = points[keep], out[keep]
        normals = None if normals is None else normals[keep]
        properties = {k: v[keep] for k, v in properties.items()}
        removed = (
            f"; removed {keep.size - keep.sum()} outlier(s) (outlier score above "
            f"{smoother.outlier_threshold:g})"
        )
    progress.update(f"writing {args.output}")
    existed = os.path.exists(args.output)
    try:
        write_point_cloud(args.output, out, normals=normals, properties=properties)
    except OSError as exc:
        left = f"{args.output!r} is unchanged" if existed else "nothing was written"
        raise UserError(f"cannot write {args.output!r}: {exc.strerror or exc}; {left}") from None
    moved = np.hypot.reduce(out - points, axis=1)  # no overflow of the squares at 1e200
    progress.message(
        f"Smoothed {n_points} points from {args.input} with k = {_used_neighbors(smoother, args)}, "
        f"{args.selection} {args.criterion} selection: degree "
        f"{_describe(smoother.degree_, 'degree')}, rho {_describe(smoother.rho_, 'rho')}, "
        f"{smoother.n_passes_} pass(es); mean displacement "
        f"{moved.mean():.4g} (max {moved.max():.4g}){removed}; wrote {args.output} "
        f"in {time.perf_counter() - t0:.1f} s",
        sys.stdout,
    )
    return 0


def _used_neighbors(smoother, args):
    """The neighborhood size the smoothing used, and whether it blended, for the summary."""
    used = smoother.n_neighbors_
    said = f"{used}, blended" if smoother.blend_ else f"{used}"
    if used != args.neighbors:
        said += f" (chosen; --neighbors {args.neighbors})"
    return said


# --------------------------------------------------------------------- parser
class _Parser(argparse.ArgumentParser):
    """argparse, with every usage error as one ``skrbf: error:`` line (exit 2)."""

    def error(self, message):
        if "--neighbours" in message:
            message += " (the neighbor pool option is --neighbor-pool)"
        raise UserError(f"{message} (see '{self.prog} --help')")


def _build_parser():
    parser = _Parser(
        prog="skrbf", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress line on stderr (it is shown only when stderr is a terminal)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    paper = sub.add_parser(
        "paper",
        parents=[common],
        help="reproduce the paper's study on the bunny",
        description="Reproduce Liew, Ramli & Majid (2016) on the bundled Stanford bunny: "
        "tables (Markdown, CSV) and figures (PNG) in OUTDIR/FRAME-POOL/.",
    )
    paper.add_argument(
        "outdir",
        nargs="?",
        default="skrbf-paper-output",
        metavar="OUTDIR",
        help="output folder, created if missing (default: skrbf-paper-output)",
    )
    paper.add_argument(
        "--points",
        type=int,
        default=200,
        metavar="N",
        help="random bunny points, one neighborhood each (default: 200, the paper's)",
    )
    paper.add_argument(
        "--neighbors",
        type=int,
        default=50,
        metavar="K",
        help="neighborhood size k, at least 4 and at most the size of the neighbor pool "
        "(default: 50, the paper's)",
    )
    paper.add_argument(
        "--bootstraps",
        type=int,
        default=50,
        metavar="B",
        help="bootstrap sets per neighborhood, at least 1 (default: 50, the paper's)",
    )
    paper.add_argument(
        "--noise",
        type=_noise_levels,
        default=(0.0, 0.25, 0.5, 1.0),
        metavar="LEVELS",
        help="noise levels in units of h, comma-separated, distinct, >= 0 "
        "(default: 0,0.25,0.5,1.0)",
    )
    paper.add_argument(
        "--neighbor-pool",
        choices=["sample", "all", "both"],
        default="both",
        help="take the k neighbors among the selected points (the paper), "
        "among all vertices, or run both (default: both)",
    )
    paper.add_argument(
        "--frame",
        choices=["model", "local", "both"],
        default="model",
        help="z = f(x, y) in model coordinates (the paper), in local PCA frames, or both "
        "(default: model)",
    )
    paper.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="seeds the point sample, the noise and the bootstrap sets (default: 0)",
    )
    paper.set_defaults(func=_paper_command)

    smooth = sub.add_parser(
        "smooth",
        parents=[common],
        help="smooth a point cloud (.xyz or .ply)",
        description="Smooth a point cloud with local thin plate splines "
        "(skrbf.surface.LocalTPSSmoother). OUTPUT may be INPUT: it is written atomically. "
        "A .ply OUTPUT keeps the other vertex properties of a .ply INPUT (colours, "
        "intensity, ...) unchanged, row for row, and gets the normals (nx ny nz).",
    )
    smooth.add_argument("input", metavar="INPUT", help="point cloud to read: .xyz, .txt or .ply")
    smooth.add_argument(
        "output",
        metavar="OUTPUT",
        help="file to write (.xyz, .txt or .ply; its folder must exist)",
    )
    smooth.add_argument(
        "--neighbors",
        type=int,
        default=50,
        metavar="K",
        help="neighborhood size k, at least 5 (default: 50)",
    )
    smooth.add_argument(
        "--degree",
        choices=["1", "2", "auto"],
        default="auto",
        help="degree of the local polynomial; auto: chosen by the criterion (default: auto)",
    )
    smooth.add_argument(
        "--selection",
        choices=["pooled", "local"],
        default="pooled",
        help="one (degree, rho) for the cloud or one per neighborhood (default: pooled)",
    )
    smooth.add_argument(
        "--criterion",
        choices=["bootstrap_loo", "loo", "gcv"],
        default="loo",
        help="how rho is chosen: bootstrap leave-one-out (Eq. 7), exact leave-one-out, "
        "or GCV (default: loo)",
    )
    smooth.add_argument(
        "--bootstraps",
        type=int,
        default=50,
        metavar="B",
        help="bootstrap sets per neighborhood for --criterion bootstrap_loo (default: 50)",
    )
    smooth.add_argument(
        "--iterations",
        type=_int_or_auto,
        default="auto",
        metavar="{N,auto}",
        help="passes, at least 1, or auto: a second pass when the noise is large (default: auto)",
    )
    smooth.add_argument(
        "--refine",
        default="auto",
        metavar="MODE",
        help="how a pass that only gives the next pass its frames smooths: one of "
        "LocalTPSSmoother's refine modes (its own fits, blended PCA planes, ...; checked "
        "by the smoother, so the CLI offers every mode it has); auto chooses by the "
        "estimated noise (default: auto)",
    )
    smooth.add_argument(
        "--blend",
        default=None,
        metavar="MODE",
        help="yes: combine every local fit's estimates at all its points with "
        "partition-of-unity weights; no: project each point on its own fit; or one of "
        "LocalTPSSmoother's blend modes, which decide between the two from the data (auto: "
        "the estimated noise, held_out: held-out points, bands: by the noise, each where "
        "it was measured best; checked by the smoother, so the CLI offers every mode it "
        "has) (default: the smoother's default, bands)",
    )
    smooth.add_argument(
        "--normals",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="write the unit normals of the smoothed surface (nx ny nz), replacing any "
        "in the input (default: yes for a .ply OUTPUT, no for .xyz)",
    )
    smooth.add_argument(
        "--remove-outliers",
        action="store_true",
        help="leave out of OUTPUT the points whose distance to the local surface, in units "
        "of the estimated noise, is above the outlier threshold (the smoother's outlier_mask_), "
        "with their normals and properties",
    )
    smooth.add_argument(
        "--outlier-threshold",
        type=float,
        default=None,
        metavar="T",
        help="the outlier score above which --remove-outliers leaves a point out "
        "(default: LocalTPSSmoother's outlier_threshold)",
    )
    smooth.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="seeds the neighborhood sample and the bootstrap sets (default: 0)",
    )
    smooth.add_argument(
        "--verbose",
        "-v",
        action="count",
        default=0,
        help="the smoother's messages on stderr (per pass: degree, rho, criterion)",
    )
    smooth.set_defaults(func=_smooth_command)

    demo = sub.add_parser(
        "demo",
        parents=[common],
        help="fit a noisy surface for several rho",
        description="Fit one noisy surface for several rho; print training and true errors.",
    )
    demo.add_argument("--n-samples", type=int, default=300, help="noisy samples (default: 300)")
    demo.add_argument(
        "--noise", type=float, default=0.1, help="noise standard deviation (default: 0.1)"
    )
    demo.add_argument("--seed", type=_seed, default=0, help="seeds the samples (default: 0)")
    demo.set_defaults(func=_demo_command)
    return parser


def main(argv=None):
    """Entry point of the ``skrbf`` console script.

    A user error (bad option, unreadable or malformed file, output that
    cannot be written) is printed as one line ``skrbf: error: ...`` on
    stderr and returns 2; only a bug in skrbf ends in a traceback.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0, 2 for a user error, 130 when interrupted.
    """
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        with Progress(enabled=False if args.quiet else None) as progress:
            return args.func(args, progress)
    except UserError as exc:
        print(f"skrbf: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("skrbf: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
