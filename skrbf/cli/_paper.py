"""The paper's study (Liew, Ramli & Majid 2016, Sect. 2.3.3 and 3), reproduced.

200 random points of the (noisy) Stanford bunny, a k = 50 nearest-neighbor
neighborhood around each, a thin plate spline height field per
neighborhood, B = 50 bootstrap sets, and the training error (Eq. 6) and
bootstrap leave-one-out error (Eq. 7) averaged over the 200 neighborhoods,
tabulated against rho for each noise level.
"""

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from sklearn.utils import check_random_state

from .._core._bootstrap import draw_bootstrap
from .._core._memory import check_memory
from .._core._multi import make_problem, many_path_errors
from .._core._path import decompose, rho_grid_from_spectrum
from .._files import atomic_write
from .._tps import ThinPlateSplineRegressor
from ..datasets import add_noise, load_bunny, mean_nn_distance
from ..exceptions import ConditioningWarning
from ..surface._frames import local_frames

__all__ = ["PAPER_RHOS", "StudyConfig", "check_config", "run_study", "write_outputs"]

#: The paper's rho grid (Tables 2-5).
PAPER_RHOS = np.array(
    [0, 3e-6, 5e-6, 7e-6, 1e-5, 5e-5, 7e-5, 1e-4, 5e-4, 7e-4, 1e-3, 2.5e-3, 3e-3, 5e-3]
)


@dataclass
class StudyConfig:
    """Settings of the study; the defaults are the paper's.

    ``neighbor_pool`` is ``"sample"`` (the k neighbors are taken among the
    selected points, as the paper says) or ``"all"`` (among all vertices);
    ``frame`` is ``"model"`` (z = f(x, y) in the model's coordinates, as the
    paper) or ``"local"`` (heights over each neighborhood's PCA plane).
    Noise levels are in units of h, the mean nearest-neighbor distance of
    the whole bunny (skrbf's convention: the paper does not define its unit).
    """

    n_points: int = 200
    n_neighbors: int = 50
    n_bootstraps: int = 50
    noise_levels: tuple = (0.0, 0.25, 0.5, 1.0)
    rhos: np.ndarray = field(default_factory=lambda: PAPER_RHOS.copy())
    neighbor_pool: str = "sample"
    frame: str = "model"
    data_driven_grid: bool = True
    n_grid: int = 20
    seed: int = 0
    figure_points: tuple = (13, 113)


#: Smallest neighborhood: a bootstrap set must keep the 3 distinct sites a
#: plane needs and leave at least one point out of bag.
MIN_NEIGHBORS = 4
#: Largest seed: check_random_state takes seeds below 2**32, and noise level
#: ``i`` is drawn with ``seed + 1 + i``.
_SEED_LIMIT = 2**32
#: Largest noise level (in units of h): beyond ~1e157 h the squared distances
#: of the noisy bunny overflow float64.
MAX_NOISE = 1e150
#: Bytes per neighborhood and squared neighbor: its kernel matrix, its
#: eigendecomposition and the bootstrap engine's working copies.
_BYTES_PER_K2 = 3 * 8


def check_config(cfg, n_vertices=None, names=None):
    """Raise ``ValueError`` for settings the study cannot run with.

    Checked before anything is computed: ``n_points`` from 2 to the number
    of bunny vertices; ``n_neighbors`` from :data:`MIN_NEIGHBORS` to the
    size of the pool the neighbors come from (``n_points`` for
    ``neighbor_pool="sample"``, the vertices for ``"all"``);
    ``n_bootstraps >= 1``; noise levels from 0 to :data:`MAX_NOISE`,
    distinct and at least one; ``neighbor_pool`` and ``frame`` known; a
    seed that every noise level can use; and the memory the neighborhoods'
    dense matrices need against skrbf's memory budget
    (:func:`skrbf._core._memory.check_memory`).

    Parameters
    ----------
    cfg : StudyConfig
        The settings.
    n_vertices : int, optional
        Vertices of the bunny (read from the dataset when omitted).
    names : dict, optional
        How to name each key in the message (the command line passes its
        option names, e.g. ``{"n_points": "--points"}``).

    Examples
    --------
    >>> from skrbf.cli._paper import StudyConfig, check_config
    >>> check_config(StudyConfig(n_points=10, n_neighbors=15))
    Traceback (most recent call last):
    ...
    ValueError: n_neighbors=15 needs at least 15 points to take the neighbors from; ...
    """
    names = names or {}

    def name(key):
        return names.get(key, key)

    def fail(key, value, must):
        if isinstance(value, tuple):  # noise levels: as they are typed
            value = ",".join(f"{v:g}" for v in value)
        else:
            value = repr(value)
        raise ValueError(f"{name(key)}={value} {must}")

    def integer(key, lo):
        value = getattr(cfg, key)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            fail(key, value, "must be an integer")
        if value < lo:
            fail(key, value, f"must be at least {lo}")
        return int(value)

    if n_vertices is None:
        n_vertices = load_bunny().vertices.shape[0]
    for key, options in (("neighbor_pool", ("sample", "all")), ("frame", ("model", "local"))):
        if getattr(cfg, key) not in options:
            fail(key, getattr(cfg, key), f"must be one of {', '.join(options)}")
    n_points = integer("n_points", 2)  # h of the selected points needs two
    if n_points > n_vertices:
        fail("n_points", n_points, f"exceeds the {n_vertices} vertices of the bunny")
    k = integer("n_neighbors", MIN_NEIGHBORS)
    pool = n_points if cfg.neighbor_pool == "sample" else n_vertices
    if k > pool:
        what = (
            f"{name('n_points')} is {n_points}"
            if cfg.neighbor_pool == "sample"
            else (f"the bunny has {n_vertices} vertices")
        )
        fail(
            "n_neighbors",
            k,
            f"needs at least {k} points to take the neighbors from; {what} "
            f"({name('neighbor_pool')}={cfg.neighbor_pool!r})",
        )
    integer("n_bootstraps", 1)
    levels = np.asarray(cfg.noise_levels, dtype=float).reshape(-1)
    if levels.size == 0:
        fail("noise_levels", tuple(cfg.noise_levels), "must hold at least one level")
    if not np.all(np.isfinite(levels)) or np.any(levels < 0):
        fail("noise_levels", tuple(cfg.noise_levels), "must be finite and >= 0")
    if np.any(levels > MAX_NOISE):
        fail(
            "noise_levels",
            tuple(cfg.noise_levels),
            f"must be at most {MAX_NOISE:g} (in units of h; beyond, the noisy coordinates "
            "overflow)",
        )
    if np.unique(levels).size != levels.size:
        fail("noise_levels", tuple(cfg.noise_levels), "must be distinct")
    rhos = np.asarray(cfg.rhos, dtype=float).reshape(-1)
    if rhos.size == 0 or not np.all(np.isfinite(rhos)) or np.any(rhos < 0):
        fail("rhos", cfg.rhos, "must be finite values >= 0, at least one")
    seed = integer("seed", 0)
    if seed + levels.size >= _SEED_LIMIT:
        fail("seed", seed, f"must be below {_SEED_LIMIT - levels.size}")
    if cfg.data_driven_grid:
        integer("n_grid", 2)
    check_memory(
        n_points * k**2 * _BYTES_PER_K2,
        what=f"the study's {n_points} neighborhoods of {k} points",
        hint=f"use fewer {name('n_points')} or {name('n_neighbors')}",
    )


def _bootstrap_sets(group_of, n_bootstraps, rng, n_min=3, max_draws=1000):
    """Bootstrap sets of one neighborhood, each with >= ``n_min`` distinct sites.

    A set with fewer distinct sites than a plane needs (possible for small
    neighborhoods, or duplicate sites) is drawn again from ``rng``, so the
    result stays a function of the seed; sets that were valid are unchanged.
    """
    sets = draw_bootstrap(group_of.size, n_bootstraps, rng)
    for b, (train, _) in enumerate(sets):
        draws = 0
        while np.unique(group_of[train]).size < n_min:
            draws += 1
            if draws > max_draws:
                raise ValueError(
                    f"a neighborhood of {group_of.size} points has only "
                    f"{np.unique(group_of).size} distinct sites: no bootstrap set of it can "
                    f"hold the {n_min} a plane needs and leave a point out; use more neighbors"
                )
            sets[b] = draw_bootstrap(group_of.size, 1, rng)[0]
            train = sets[b][0]
    return sets


def _neighborhood_data(cloud, sample_idx, cfg):
    """Per neighborhood: the 2-D sites and heights, and the member indices."""
    sample = cloud[sample_idx]
    pool = sample if cfg.neighbor_pool == "sample" else cloud
    _, nn = cKDTree(pool).query(sample, k=cfg.n_neighbors)
    pts = pool[nn]  # (n_points, k, 3)
    if cfg.frame == "model":
        return pts[:, :, :2], pts[:, :, 2], pts
    origin, basis, _ = local_frames(pool, nn)
    local = np.einsum("nkj,nij->nki", pts - origin[:, None, :], basis)
    return local[:, :, :2], local[:, :, 2], pts


def _spectra(problems):
    """Eigenvalues of each neighborhood's projected kernel matrix (one decomposition)."""
    return [decompose(d.K, d.P, np.zeros((d.K.shape[0], 1)), with_U=False).ev for d in problems]


def _data_driven_grid(spectra, scales, n_grid):
    """One grid for all neighborhoods: the union of their spectral ranges.

    Each neighborhood's range is that of ThinPlateSplineCV's default grid
    (:func:`rho_grid_from_spectrum`), in model units.
    """
    ends = np.array(
        [rho_grid_from_spectrum(ev * s**2, 3)[1:] for ev, s in zip(spectra, scales, strict=True)]
    )
    return np.concatenate([[0.0], np.geomspace(ends[:, 0].min(), ends[:, 1].max(), n_grid - 1)])


def _singular_at_zero(spectra):
    """How many neighborhoods are numerically singular at rho = 0."""
    return sum(
        1
        for ev in spectra
        if ev.size and ev.min() <= ev.size * np.finfo(float).eps * np.abs(ev).max()
    )


def run_study(cfg=None, progress=print, status=None):
    """Run the study; returns a dict of results per noise level.

    Parameters
    ----------
    cfg : StudyConfig, optional
        Settings (the paper's by default); checked by :func:`check_config`
        before anything is computed.
    progress : callable, optional
        Called with a summary line per noise level (``print`` by default;
        ``None`` for silence).
    status : callable, optional
        Called with a short note at each stage (the command line's progress
        display).

    Raises
    ------
    ValueError
        For settings the study cannot run with (see :func:`check_config`).

    Returns
    -------
    dict
        ``levels``: a list, one dict per noise level, with ``level``,
        ``h_all`` and ``h_sample`` (Table 1), ``grids`` (``{"paper": ...,
        "data-driven": ...}``, each with ``rhos``, ``training_error``,
        ``bootstrap_loo_error``, ``chosen_rho``, and the errors in units of
        ``h_all``), ``merged``, ``singular_at_zero`` and the neighborhoods
        for the figures.
    """
    cfg = cfg or StudyConfig()
    say = progress or (lambda *_: None)
    note = status or (lambda *_: None)
    bunny = load_bunny()
    V = bunny.vertices
    check_config(cfg, n_vertices=V.shape[0])
    h_clean = mean_nn_distance(V)
    rng = check_random_state(cfg.seed)
    sample_idx = np.sort(rng.choice(V.shape[0], size=cfg.n_points, replace=False))
    out = {"config": cfg, "h_clean": h_clean, "sample_idx": sample_idx, "levels": []}
    n_levels = len(cfg.noise_levels)
    for li, level in enumerate(cfg.noise_levels):
        stage = f"noise {level} ({li + 1}/{n_levels})"
        note(f"{stage}: neighborhoods")
        cloud = V if level == 0 else add_noise(V, level, random_state=cfg.seed + 1 + li)
        XY, Z, pts = _neighborhood_data(cloud, sample_idx, cfg)
        problems, scales = [], []
        for xy, z in zip(XY, Z, strict=True):
            data, scale = make_problem(xy, z, degree=1)
            problems.append(data)
            scales.append(scale)
        scales = np.asarray(scales)
        merged = sum(not d.trivial for d in problems)
        spectra = _spectra(problems)
        singular = _singular_at_zero(spectra)
        if singular:
            warnings.warn(
                f"noise {level}: {singular} of {len(problems)} neighborhoods are "
                "numerically singular at rho = 0 (near-duplicate sites); their "
                "minimum-norm solutions are used. Use rho > 0.",
                ConditioningWarning,
                stacklevel=2,
            )
        splits = [_bootstrap_sets(d.group_of, cfg.n_bootstraps, rng) for d in problems]
        grids = {"paper": np.asarray(cfg.rhos, dtype=float)}
        if cfg.data_driven_grid:
            grids["data-driven"] = _data_driven_grid(spectra, scales, cfg.n_grid)
        level_out = {
            "level": level,
            "h_all": mean_nn_distance(cloud),
            "h_sample": mean_nn_distance(cloud[sample_idx]),
            "merged": merged,
            "singular_at_zero": singular,
            "neighborhoods": (XY, Z, pts),
            "grids": {},
        }
        # One decomposition per fit serves every rho of both grids.
        note(f"{stage}: {len(problems)} x {cfg.n_bootstraps} bootstrap fits")
        names = list(grids)
        all_rhos = np.concatenate([grids[k] for k in names])
        res = many_path_errors(
            problems,
            all_rhos[None, :] / scales[:, None] ** 2,
            splits=splits,
            size_scaling=False,  # the paper fits each bootstrap set with rho itself
        )
        start = 0
        for name in names:
            rhos = grids[name]
            sl = slice(start, start + rhos.size)
            start += rhos.size
            train = res["training_error"][:, sl].mean(axis=0)
            err1 = res["bootstrap_loo_error"][:, sl].mean(axis=0)
            j = int(np.argmin(err1))
            level_out["grids"][name] = {
                "rhos": rhos,
                "training_error": train,
                "bootstrap_loo_error": err1,
                "chosen_rho": float(rhos[j]),
                "chosen_index": j,
            }
        out["levels"].append(level_out)
        say(
            f"  noise {level:<4}: h = {level_out['h_all']:.3g}, chosen rho "
            + ", ".join(f"{k} {v['chosen_rho']:.3g}" for k, v in level_out["grids"].items())
            + f" ({merged} neighborhoods with merged duplicate sites, {singular} singular "
            "at rho = 0)"
        )
    return out


def _table(rhos, train, err1, chosen, unit=None):
    lines = ["| rho | training error | bootstrap LOO error |", "|---:|---:|---:|"]
    for j, rho in enumerate(rhos):
        t, e = train[j], err1[j]
        if unit:
            t, e = t / unit, e / unit
        mark = "**" if j == chosen else ""
        lines.append(f"| {rho:.4g} | {mark}{t:.4f}{mark} | {mark}{e:.4f}{mark} |")
    return "\n".join(lines)


def write_outputs(results, outdir, progress=print, status=None):
    """Write tables (Markdown and CSV) and figures (PNG) to ``outdir``.

    Returns the list of files written. Each file is written atomically (a
    temporary file in ``outdir`` renamed into place), so a failed write
    leaves an earlier run's file unchanged and nothing partial. Figures
    need matplotlib (the ``plot`` extra); without it they are skipped with
    a message. ``status`` is called with a note per figure.
    """
    say = progress or (lambda *_: None)
    note = status or (lambda *_: None)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    cfg = results["config"]
    written = []
    md = [
        "# Liew, Ramli & Majid (2016) reproduced with skrbf",
        "",
        f"Stanford bunny (Stanford 3D Scanning Repository), {cfg.n_points} random points, "
        f"k = {cfg.n_neighbors} neighbors among the "
        f"{'selected points' if cfg.neighbor_pool == 'sample' else 'all vertices'}, "
        f"{'z = f(x, y) in model coordinates' if cfg.frame == 'model' else 'local PCA frames'}, "
        f"B = {cfg.n_bootstraps}. Noise in units of h = {results['h_clean']:.6g} (the clean "
        "bunny's mean nearest-neighbor distance). Errors are means over the neighborhoods; "
        "bold: the minimum of the bootstrap LOO error.",
        "",
        "## Table 1: h for each noise level",
        "",
        "| noise | h (all vertices) | h (selected points) |",
        "|---:|---:|---:|",
    ]
    for lv in results["levels"]:
        md.append(f"| {lv['level']} | {lv['h_all']:.6g} | {lv['h_sample']:.6g} |")
    for t_no, lv in enumerate(results["levels"], start=2):
        for name, g in lv["grids"].items():
            md += [
                "",
                f"## Table {t_no} ({name} grid): noise level {lv['level']}",
                "",
                _table(g["rhos"], g["training_error"], g["bootstrap_loo_error"], g["chosen_index"]),
                "",
                f"Chosen rho: {g['chosen_rho']:.4g}. In units of h:",
                "",
                _table(
                    g["rhos"],
                    g["training_error"],
                    g["bootstrap_loo_error"],
                    g["chosen_index"],
                    unit=lv["h_all"],
                ),
            ]
            csv = outdir / f"errors_noise{lv['level']}_{name}.csv"
            with atomic_write(csv) as f:
                np.savetxt(
                    f,
                    np.column_stack([g["rhos"], g["training_error"], g["bootstrap_loo_error"]]),
                    delimiter=",",
                    header="rho,training_error,bootstrap_loo_error",
                    comments="",
                )
            written.append(csv)
    md += [
        "",
        "## Chosen rho per noise level",
        "",
        "| noise | " + " | ".join(results["levels"][0]["grids"]) + " |",
        "|---:|" + "---:|" * len(results["levels"][0]["grids"]),
    ]
    for lv in results["levels"]:
        md.append(
            f"| {lv['level']} | "
            + " | ".join(f"{g['chosen_rho']:.4g}" for g in lv["grids"].values())
            + " |"
        )
    tables = outdir / "tables.md"
    with atomic_write(tables) as f:
        f.write("\n".join(md) + "\n")
    written.append(tables)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        say("  matplotlib is not installed (pip install 'skrbf[plot]'): figures skipped")
        return written
    note("figure: error curves")
    written.append(_figure_curves(results, outdir, plt))
    written += _figure_surfaces(results, outdir, plt, note)
    return written


def _save_figure(fig, path, plt):
    """Save a PNG atomically (and close the figure even when the write fails)."""
    try:
        with atomic_write(path, "wb") as f:
            fig.savefig(f, format="png", dpi=110)
    finally:
        plt.close(fig)


def _figure_curves(results, outdir, plt):
    levels = results["levels"]
    fig, axes = plt.subplots(1, len(levels), figsize=(4 * len(levels), 3.4), squeeze=False)
    for ax, lv in zip(axes[0], levels, strict=True):
        g = lv["grids"]["paper"]
        x = np.arange(g["rhos"].size)
        ax.plot(x, g["training_error"], "o-", label="training error (Eq. 6)")
        ax.plot(x, g["bootstrap_loo_error"], "s-", label="bootstrap LOO (Eq. 7)")
        ax.axvline(g["chosen_index"], color="k", ls=":", lw=1)
        ax.set_xticks(x[::2], [f"{r:.0e}" if r else "0" for r in g["rhos"][::2]], rotation=45)
        ax.set_title(f"noise {lv['level']}")
        ax.set_xlabel("rho")
    axes[0, 0].set_ylabel("mean absolute error")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Fig. 2: errors against rho (paper grid)")
    fig.tight_layout()
    path = outdir / "fig2_error_curves.png"
    _save_figure(fig, path, plt)
    return path


def _figure_surfaces(results, outdir, plt, note):
    written = []
    cfg = results["config"]
    for lv in results["levels"]:
        note(f"figure: surfaces at noise {lv['level']}")
        XY, Z, _ = lv["neighborhoods"]
        chosen = lv["grids"]["paper"]["chosen_rho"]
        fig = plt.figure(figsize=(9, 4.2))
        for col, i in enumerate(cfg.figure_points):
            i = min(i, XY.shape[0] - 1)
            xy, z = XY[i], Z[i]
            gx = np.linspace(xy[:, 0].min(), xy[:, 0].max(), 30)
            gy = np.linspace(xy[:, 1].min(), xy[:, 1].max(), 30)
            GX, GY = np.meshgrid(gx, gy)
            grid = np.column_stack([GX.ravel(), GY.ravel()])
            for row, rho in enumerate((0.0, chosen)):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ConditioningWarning)
                    fit = ThinPlateSplineRegressor(rho=rho).fit(xy, z)
                ax = fig.add_subplot(1, 4, 2 * col + row + 1, projection="3d")
                ax.plot_surface(
                    GX,
                    GY,
                    fit.predict(grid).reshape(GX.shape),
                    cmap="viridis",
                    alpha=0.8,
                    linewidth=0,
                )
                ax.scatter(xy[:, 0], xy[:, 1], z, color="green", s=4)
                ax.set_title(f"point {i}, rho={rho:.3g}", fontsize=8)
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_zticks([])
        fig.suptitle(f"Figs. 3-10: local surfaces at noise {lv['level']} (rho = 0 vs chosen)")
        fig.tight_layout()
        path = outdir / f"fig_surfaces_noise{lv['level']}.png"
        _save_figure(fig, path, plt)
        written.append(path)
    return written
