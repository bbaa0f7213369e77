"""Classical point-cloud smoothers beside skrbf's default, each tuned with the ground truth.

Run through ``python benchmarks/bench_surface.py --peers [options]`` (or
this file directly, same options). For every test cloud (the Stanford bunny
at noise 0.25 / 0.5 / 1 / 2 h, and clouds with an exact surface from
:func:`skrbf.datasets.make_surface_cloud`: a torus, a spherical cap with a
boundary, and a sphere of uneven density) it runs, in one process:

- skrbf's ``LocalTPSSmoother()`` with its defaults (everything chosen from
  the data, no ground truth), once;
- each peer over a grid of its parameters; the setting with the lowest
  surface-distance ratio **against the ground truth** is reported (a user
  without a clean surface cannot tune this way: the peers' rows are their
  best case). Where the best lies at the edge of a numeric parameter's
  range, the range is extended past that edge (up to three more values) while
  that improves the ratio; a setting still at the edge is marked ``*``.

Peers (each skipped, with a note, when its package is missing):

- MeshLab APSS and RIMLS (``pymeshlab``: ``compute_mls_projection_apss`` /
  ``_rimls``, every point projected onto the point-set surface, normals from
  ``compute_normal_for_point_clouds``);
- CGAL jet smoothing and bilateral smoothing (the ``cgal`` package's
  ``Point_set_processing_3``: ``jet_smooth_point_set``,
  ``bilateral_smooth_point_set`` with jet normals oriented by
  ``mst_orient_normals``);
- Open3D's point-cloud smoothing filters (``open3d`` >= 0.20 has them on
  ``PointCloud``: ``smooth_mls``, a weighted tangent-plane projection;
  ``smooth_bilateral``; ``smooth_taubin``; ``smooth_laplacian``).

Metrics, per cloud: the surface-distance ratio (mean distance of the
smoothed points to the clean surface over the noisy input's; the bunny's
surface is its mesh, :func:`skrbf.surface.distance_to_mesh`; the shapes'
distances are exact), the RMS distance to the surface in units of h, the
vertex-distance ratio (mean distance of each smoothed point to its own clean
point over the noisy input's) and the wall time of one run of the reported
setting (skrbf's: its one default run), with the ratio to skrbf's time.

``--outliers`` adds the outlier-mask comparison: the bunny at 0.5 h (or at
each of ``--outlier-levels``) with 1% of its points pushed 4-20 h off the
surface; skrbf's ``outlier_mask_``
(default threshold, no ground truth) against Open3D's
``remove_statistical_outlier`` and CGAL's ``remove_outliers``, each of those
at its best F1 over a grid (ground truth), and skrbf's ``outlier_score_`` at
its best threshold (ground truth) for comparison, and the F1 of that score
at every threshold of :data:`OUTLIER_THRESHOLDS`. ``--outliers-only`` runs
only this; ``--outlier-peers no`` leaves the peers out.
"""

import argparse
import importlib
import importlib.metadata
import itertools
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from skrbf.datasets import add_noise, load_bunny, make_surface_cloud, mean_nn_distance
from skrbf.surface import LocalTPSSmoother, distance_to_mesh


# ----------------------------------------------------------------- the peers
def _meshlab_project(points, normal_k, filter_name, **params):
    """Project a copy of ``points`` onto the MLS surface of ``points`` (MeshLab).

    The point set (mesh 0, normals from its k nearest neighbours, per-vertex
    radii computed by the filter) and the points to project (mesh 1, a copy)
    are separate meshes: projecting a mesh onto itself (controlmesh ==
    proxymesh, the filters' default) crashes with a segmentation fault in
    pymeshlab 2025.7 and 2023.12 (``GaelMls::MlsSurface::computeNeighborhood``).
    """
    import pymeshlab

    P = np.ascontiguousarray(points, dtype=np.float64)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=P), "points")
    ms.compute_normal_for_point_clouds(k=normal_k, smoothiter=0)
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=P), "projected")
    ms.set_current_mesh(0)
    getattr(ms, filter_name)(controlmesh=0, proxymesh=1, **params)
    out = np.asarray(ms.mesh(1).vertex_matrix(), dtype=np.float64)
    if out.shape != P.shape:  # the projection keeps every vertex, in order
        raise RuntimeError(f"MeshLab returned {out.shape[0]} points for {P.shape[0]}")
    return out


def meshlab_apss(points, *, normal_k, filterscale, sphericalparameter):
    return _meshlab_project(
        points,
        normal_k,
        "compute_mls_projection_apss",
        filterscale=filterscale,
        sphericalparameter=sphericalparameter,
        accuratenormal=True,
    )


def meshlab_rimls(points, *, normal_k, filterscale, sigman):
    return _meshlab_project(
        points, normal_k, "compute_mls_projection_rimls", filterscale=filterscale, sigman=sigman
    )


def _cgal_set(points):
    from CGAL.CGAL_Point_set_3 import Point_set_3

    ps = Point_set_3()
    ps.insert_range(np.ascontiguousarray(points, dtype=np.float64).ravel())
    return ps


def _cgal_points(ps, n):
    if ps.size() != n:
        raise RuntimeError(f"CGAL returned {ps.size()} points for {n}")
    return np.array([(q.x(), q.y(), q.z()) for q in (ps.point(i) for i in range(n))])


def cgal_jet(points, *, k):
    from CGAL.CGAL_Point_set_processing_3 import jet_smooth_point_set

    ps = _cgal_set(points)
    jet_smooth_point_set(ps, k)
    return _cgal_points(ps, points.shape[0])


def cgal_bilateral(points, *, k, sharpness_angle, iterations):
    from CGAL.CGAL_Point_set_processing_3 import (
        bilateral_smooth_point_set,
        jet_estimate_normals,
        mst_orient_normals,
    )

    ps = _cgal_set(points)
    ps.add_normal_map()
    jet_estimate_normals(ps, k)
    mst_orient_normals(ps, k)
    for _ in range(iterations):
        bilateral_smooth_point_set(ps, k, sharpness_angle=sharpness_angle)
    return _cgal_points(ps, points.shape[0])


def _o3d_cloud(points):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    return pcd


def _o3d_points(pcd, n):
    out = np.asarray(pcd.points, dtype=np.float64)
    if out.shape != (n, 3):
        raise RuntimeError(f"Open3D returned {out.shape[0]} points for {n}")
    return out


def open3d_mls(points, *, radius, h):
    import open3d as o3d

    param = o3d.geometry.KDTreeSearchParamHybrid(radius=radius * h, max_nn=400)
    return _o3d_points(_o3d_cloud(points).smooth_mls(param), points.shape[0])


def open3d_bilateral(points, *, radius, sigma_r, h):
    import open3d as o3d

    param = o3d.geometry.KDTreeSearchParamHybrid(radius=radius * h, max_nn=400)
    out = _o3d_cloud(points).smooth_bilateral(param, sigma_s=radius * h / 2, sigma_r=sigma_r * h)
    return _o3d_points(out, points.shape[0])


def open3d_taubin(points, *, iterations, knn):
    out = _o3d_cloud(points).smooth_taubin(iterations=iterations, knn=knn)
    return _o3d_points(out, points.shape[0])


def open3d_laplacian(points, *, iterations, knn):
    out = _o3d_cloud(points).smooth_laplacian(iterations=iterations, lambda_=0.5, knn=knn)
    return _o3d_points(out, points.shape[0])


def _grid(**axes):
    keys = list(axes)
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*axes.values())]


@dataclass
class Peer:
    name: str
    module: str  # the package it needs
    run: callable
    grid: list  # parameter settings; a value "h" is filled with the cloud's spacing
    needs_h: bool = False
    note: str = ""


PEERS = [
    Peer(
        "MeshLab APSS",
        "pymeshlab",
        meshlab_apss,
        _grid(normal_k=[10, 30], filterscale=[2.0, 3.0, 4.5, 7.0, 10.0], sphericalparameter=[1.0]),
    ),
    Peer(
        "MeshLab RIMLS",
        "pymeshlab",
        meshlab_rimls,
        _grid(normal_k=[10, 30], filterscale=[2.0, 3.0, 4.5, 7.0, 10.0], sigman=[0.75]),
    ),
    Peer("CGAL jet", "CGAL", cgal_jet, _grid(k=[24, 50, 100, 180])),
    Peer(
        "CGAL bilateral",
        "CGAL",
        cgal_bilateral,
        _grid(k=[24, 50, 100], sharpness_angle=[30.0], iterations=[1, 3]),
    ),
    Peer("Open3D smooth_mls", "open3d", open3d_mls, _grid(radius=[2.0, 3.0, 4.5, 7.0]), True),
    Peer(
        "Open3D smooth_bilateral",
        "open3d",
        open3d_bilateral,
        _grid(radius=[3.0, 5.0, 8.0], sigma_r=[1.0, 3.0]),
        True,
    ),
    Peer(
        "Open3D smooth_taubin",
        "open3d",
        open3d_taubin,
        _grid(iterations=[10, 30, 100], knn=[10, 30]),
    ),
    Peer(
        "Open3D smooth_laplacian",
        "open3d",
        open3d_laplacian,
        _grid(iterations=[2, 5, 15], knn=[10, 30]),
    ),
]


_DISTRIBUTIONS = {"pymeshlab": "pymeshlab", "CGAL": "cgal", "open3d": "open3d"}


def available(module):
    """The installed version of the package of ``module``, or None when it cannot be imported."""
    try:
        importlib.import_module(module)
    except ImportError:
        return None
    try:
        return importlib.metadata.version(_DISTRIBUTIONS.get(module, module))
    except importlib.metadata.PackageNotFoundError:
        return "?"


# -------------------------------------------------------------- test clouds
@dataclass
class Cloud:
    name: str
    clean: np.ndarray
    noisy: np.ndarray
    surface_distance: callable  # points -> distance to the clean surface
    h: float
    base_surface: float = field(init=False)
    base_vertex: float = field(init=False)

    def __post_init__(self):
        self.base_surface = self.surface_distance(self.noisy).mean()
        self.base_vertex = np.linalg.norm(self.noisy - self.clean, axis=1).mean()

    def metrics(self, out):
        d = self.surface_distance(out)
        return {
            "surface": d.mean() / self.base_surface,
            "rms_h": np.sqrt(np.mean(d**2)) / self.h,
            "vertex": np.linalg.norm(out - self.clean, axis=1).mean() / self.base_vertex,
        }


def clouds(levels, shapes, shape_levels, n_shape_points, seed=0):
    """The test clouds: the bunny at every level, then each shape at ``shape_levels``."""
    if "bunny" in shapes:
        bunny = load_bunny()
        V, F = bunny.vertices, bunny.faces
        h = mean_nn_distance(V)
        for lv in levels:
            noisy = add_noise(V, lv, random_state=seed)
            yield Cloud(
                f"bunny {lv:g} h", V, noisy, lambda P, V=V, F=F: distance_to_mesh(P, V, F), h
            )
    specs = {
        "torus": ("torus", {}),
        "cap": ("cap", {}),
        "uneven": ("sphere", {"density_ratio": 10.0}),
    }
    for name in shapes:
        if name == "bunny":
            continue
        kind, kwargs = specs[name]
        shape = make_surface_cloud(kind, n_shape_points, random_state=seed, **kwargs)
        label = {"torus": "torus", "cap": "cap (boundary)", "uneven": "sphere, density x10"}[name]
        h = mean_nn_distance(shape.points)
        for lv in shape_levels:
            noisy = add_noise(shape.points, lv, random_state=seed)
            yield Cloud(f"{label} {lv:g} h", shape.points, noisy, shape.distance, h)


def cloud_from_spec(spec, n_shape_points, seed=0):
    """The one :class:`Cloud` of a ``"shape:level"`` spec (``"bunny:2"``, ``"torus:1"``)."""
    shape, level = spec.split(":")
    level = float(level)
    if shape == "bunny":
        (cloud,) = clouds([level], ["bunny"], [], n_shape_points, seed)
    else:
        (cloud,) = clouds([], [shape], [level], n_shape_points, seed)
    return cloud


# ------------------------------------------------------------------ running
def _timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def _axes(grid):
    """The values of each parameter in ``grid``, sorted."""
    return {k: sorted({p[k] for p in grid}) for k in grid[0]}


def _beyond(values, best):
    """The next value past the edge of a numeric axis that ``best`` is at, or None."""
    if len(values) < 2 or isinstance(values[0], bool) or best not in (values[0], values[-1]):
        return None
    if best == values[-1]:
        nxt = values[-1] * values[-1] / values[-2]
    else:
        nxt = values[0] * values[0] / values[1]
    nxt = round(nxt) if isinstance(values[0], int) else float(f"{nxt:.3g}")
    return None if nxt in values or nxt <= 0 else nxt


def tune(peer, cloud, max_extensions=3):
    """The peer's best setting on ``cloud`` by surface-distance ratio (ground truth).

    Every setting of the grid, then, while the best lies at the edge of a
    numeric axis, one more value beyond that edge (the axis's last ratio
    again, the other parameters at their best), up to ``max_extensions``
    times per axis. Returns (params, metrics, seconds, at_edge) or None.
    """
    tried = {}

    def evaluate(params):
        key = tuple(sorted(params.items()))
        if key in tried:
            return tried[key]
        kwargs = dict(params, h=cloud.h) if peer.needs_h else params
        try:
            out, dt = _timed(peer.run, cloud.noisy, **kwargs)
        except Exception as exc:  # a peer's own failure is reported, not fatal
            warnings.warn(f"{peer.name} {params}: {exc}", stacklevel=1)
            out, dt = None, None
        ok = out is not None and np.all(np.isfinite(out))
        tried[key] = (params, cloud.metrics(out), dt) if ok else None
        return tried[key]

    results = [r for r in map(evaluate, peer.grid) if r is not None]
    if not results:
        return None
    best = min(results, key=lambda r: r[1]["surface"])
    axes = _axes(peer.grid)
    for name, values in axes.items():
        for _ in range(max_extensions):
            nxt = _beyond(values, best[0][name])
            if nxt is None:
                break
            values = sorted([*values, nxt])
            r = evaluate(dict(best[0], **{name: nxt}))
            if r is None or r[1]["surface"] >= best[1]["surface"]:
                break
            best = r
        axes[name] = values
    params, m, dt = best
    edge = any(_beyond(axes[k], params[k]) is not None for k in params)
    return params, m, dt, edge


def _describe(params):
    return ", ".join(
        f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items()
    )


def run(levels, shapes, shape_levels, n_shape_points, peer_names=None, seed=0, out=print):
    peers = [p for p in PEERS if peer_names is None or p.name in peer_names]
    missing = sorted({p.module for p in peers if available(p.module) is None})
    for module in missing:
        out(f"(not installed: {module}; its peers are skipped)")
    peers = [p for p in peers if p.module not in missing]
    versions = {p.module: available(p.module) for p in peers}
    out(
        "versions: "
        + ", ".join(f"{m} {v}" for m, v in sorted(versions.items()))
        + f"; skrbf LocalTPSSmoother() defaults; {len(peers)} peers, grids of "
        + "/".join(str(len(p.grid)) for p in peers)
        + " settings"
    )
    rows = []
    for cloud in clouds(levels, shapes, shape_levels, n_shape_points, seed):
        smoother = LocalTPSSmoother(random_state=0)
        smoothed, t_skrbf = _timed(smoother.fit_transform, cloud.noisy)
        m = cloud.metrics(smoothed)
        rows.append(
            (cloud.name, "skrbf LocalTPSSmoother()", "defaults (no ground truth)", m, t_skrbf, 1.0)
        )
        out(_row(rows[-1]), flush=True)
        for peer in peers:
            best = tune(peer, cloud)
            if best is None:
                rows.append((cloud.name, peer.name, "failed", None, None, None))
                continue
            params, pm, dt, edge = best
            rows.append(
                (
                    cloud.name,
                    peer.name,
                    _describe(params) + (" *" if edge else ""),
                    pm,
                    dt,
                    dt / t_skrbf,
                )
            )
            out(_row(rows[-1]), flush=True)
    return rows


def _row(row):
    cloud, method, setting, m, dt, ratio = row
    if m is None:
        return f"{cloud:<24} {method:<26} {setting}"
    return (
        f"{cloud:<24} {method:<26} {m['surface']:7.3f} {m['rms_h']:7.3f} {m['vertex']:7.3f} "
        f"{dt:8.2f} {ratio:7.3f}  {setting}"
    )


def rows_from_log(logs):
    """The table rows back from what :func:`run` printed (``_row``'s fixed columns).

    ``logs`` is a list of runs, each a list of lines. A (cloud, method) pair
    seen again is left out: the first row counts. A peer's row from a run
    whose own skrbf row of that cloud was left out gets a dagger: its time
    ratio is against that run's skrbf time, not the one in the table.
    """
    rows, seen = [], set()
    for lines in logs:
        second = set()  # clouds whose skrbf row of this run was a repeat
        for line in lines:
            parts = line[51:].split(None, 5) if len(line) > 51 else []
            try:
                surface, rms, vertex, dt, ratio = map(float, parts[:5])
            except ValueError:
                continue
            setting = parts[5].strip() if len(parts) > 5 else ""
            metrics = {"surface": surface, "rms_h": rms, "vertex": vertex}
            key = (line[:24].strip(), line[25:51].strip())
            if key[1].startswith("skrbf") and key in seen:
                second.add(key[0])
            if key in seen:
                continue
            seen.add(key)
            if key[0] in second:
                setting += " (†)"
            rows.append((*key, setting, metrics, dt, ratio))
    return rows


def rst_table(rows):
    """The rows as an RST list-table (for docs/user_guide/surface_benchmark.rst)."""
    lines = [
        ".. list-table::",
        "   :header-rows: 1",
        "",
        "   * - Cloud",
        "     - Method",
        "     - Surface-distance ratio",
        "     - RMS distance (h)",
        "     - Vertex-distance ratio",
        "     - Time (s)",
        "     - Time / skrbf",
        "     - Setting (peers: best of the grid, ground truth)",
    ]
    for cloud, method, setting, m, dt, ratio in rows:
        cells = [cloud, method]
        if m is None:
            cells += ["", "", "", "", "", setting]
        else:
            cells += [
                f"{m['surface']:.3f}",
                f"{m['rms_h']:.3f}",
                f"{m['vertex']:.3f}",
                f"{dt:.2f}",
                f"{ratio:.3f}",
                setting.replace("*", r"\*"),
            ]
        lines.append(f"   * - {cells[0]}")
        lines += [f"     - {c}" for c in cells[1:]]
    return "\n".join(lines)


# ------------------------------------------------------------------ outliers
def _with_outliers(seed=0, level=0.5, fraction=0.01):
    """The bunny at noise ``level`` with ``fraction`` of its points pushed 4-20 h away.

    Returns ``(noisy, truth)``: the points and the mask of the displaced points
    that end up more than three noise standard deviations from the surface.
    """
    bunny = load_bunny()
    V = bunny.vertices
    h = mean_nn_distance(V)
    rng = np.random.default_rng(seed)
    noisy = add_noise(V, level, random_state=seed)
    n_out = round(fraction * V.shape[0])
    idx = rng.choice(V.shape[0], n_out, replace=False)
    direction = rng.normal(size=(n_out, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    noisy[idx] += direction * rng.uniform(4, 20, n_out)[:, None] * h
    truth = np.zeros(V.shape[0], bool)
    truth[idx] = True
    # a displaced point can land near another part of the surface: not an outlier then
    truth &= distance_to_mesh(noisy, V, bunny.faces) > 3 * level * h
    return noisy, truth


def _scores(mask, truth):
    tp = np.sum(mask & truth)
    precision = tp / max(mask.sum(), 1)
    recall = tp / max(truth.sum(), 1)
    f1 = 2 * precision * recall / max(precision + recall, 1e-300)
    return precision, recall, f1


def open3d_outliers(points, *, nb_neighbors, std_ratio):
    _, kept = _o3d_cloud(points).remove_statistical_outlier(nb_neighbors, std_ratio)
    mask = np.ones(points.shape[0], bool)
    mask[np.asarray(kept, dtype=int)] = False
    return mask


def cgal_outliers(points, *, k, threshold_percent):
    from CGAL.CGAL_Point_set_processing_3 import remove_outliers

    ps = _cgal_set(points)
    remove_outliers(ps, k, threshold_percent=threshold_percent)
    mask = np.array([ps.is_removed(i) for i in range(points.shape[0])])
    return mask


OUTLIER_PEERS = [
    (
        "Open3D remove_statistical_outlier",
        "open3d",
        open3d_outliers,
        _grid(nb_neighbors=[10, 20, 50], std_ratio=[1.0, 2.0, 3.0, 4.0]),
    ),
    (
        "CGAL remove_outliers",
        "CGAL",
        cgal_outliers,
        _grid(k=[10, 24, 50], threshold_percent=[0.5, 1.0, 2.0, 5.0]),
    ),
]


#: Thresholds of ``outlier_score_`` whose F1 ``run_outliers`` prints beside the default's.
OUTLIER_THRESHOLDS = (2, 2.5, 3, 3.5, 4, 5, 6, 8, 10, 15)


def run_outliers(level=0.5, peers=True, out=print):
    """The outlier-mask comparison on the bunny at noise ``level`` (h).

    Returns the rows ``(method, setting, precision, recall, f1, seconds)``;
    skrbf's ``outlier_score_`` is also reported at every threshold of
    :data:`OUTLIER_THRESHOLDS` (one line, F1 only).
    """
    noisy, truth = _with_outliers(level=level)
    out(f"outliers: bunny at {level:g} h, {truth.sum()} points pushed 4-20 h off the surface")
    rows = []
    smoother = LocalTPSSmoother(random_state=0)
    _, dt_skrbf = _timed(smoother.fit, noisy)
    mask = getattr(smoother, "outlier_mask_", None)
    if mask is None:
        out("skrbf LocalTPSSmoother has no outlier_mask_ yet: its row is left out")
    else:
        rows.append(
            (
                "skrbf outlier_mask_",
                f"default outlier_threshold={smoother.outlier_threshold:g} (no ground truth)",
                *_scores(mask, truth),
                dt_skrbf,
            )
        )
        out(_outlier_row(rows[-1]), flush=True)
        # the same scores at the threshold with the best F1 (ground truth, as the peers)
        score = smoother.outlier_score_
        by_t = [(t, _scores(score > t, truth)) for t in OUTLIER_THRESHOLDS]
        best = max(by_t, key=lambda ts: ts[1][2])
        rows.append(("skrbf outlier_score_ > t", f"best t={best[0]:g}", *best[1], dt_skrbf))
        out(_outlier_row(rows[-1]), flush=True)
        out(
            "skrbf F1 by threshold: "
            + ", ".join(f"t={t:g} {s[2]:.3f} ({(score > t).sum()} flagged)" for t, s in by_t),
            flush=True,
        )
    for name, module, fn, grid in OUTLIER_PEERS if peers else ():
        if available(module) is None:
            out(f"(not installed: {module})")
            continue
        best = None
        for params in grid:
            m, dt = _timed(fn, noisy, **params)
            s = _scores(m, truth)
            if best is None or s[2] > best[1][2]:
                best = (params, s, dt)
        rows.append((name, _describe(best[0]), *best[1], best[2]))
        out(_outlier_row(rows[-1]), flush=True)
    return rows


def _outlier_row(row):
    name, setting, p, r, f1, dt = row
    return f"{name:<36} precision {p:.3f} recall {r:.3f} F1 {f1:.3f} {dt:7.2f}s  {setting}"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--levels", default="0.25,0.5,1,2", help="bunny noise levels (h)")
    parser.add_argument("--shapes", default="bunny,torus,cap,uneven")
    parser.add_argument("--shape-levels", default="1", help="noise levels of the shapes")
    parser.add_argument("--shape-points", type=int, default=20000)
    parser.add_argument("--only", default=None, help="comma-separated peer names to run")
    parser.add_argument("--outliers", action="store_true", help="also the outlier masks")
    parser.add_argument("--outliers-only", action="store_true", help="only the outlier masks")
    parser.add_argument(
        "--outlier-levels", default="0.5", help="noise levels (h) of the outlier comparison"
    )
    parser.add_argument(
        "--outlier-peers",
        default="yes",
        choices=["yes", "no"],
        help="also run the outlier peers (no: only skrbf's scores)",
    )
    parser.add_argument("--rst", default=None, help="also write the table as RST to this file")
    parser.add_argument(
        "--rst-from",
        nargs="+",
        default=None,
        metavar="LOG",
        help="only print the RST table of the rows in these saved outputs of earlier runs",
    )
    args = parser.parse_args(argv)
    if args.rst_from:
        logs = []
        for path in args.rst_from:
            with open(path) as f:
                logs.append(f.read().splitlines())
        print(rst_table(rows_from_log(logs)))
        return
    levels = [float(v) for v in args.levels.split(",")]
    shape_levels = [float(v) for v in args.shape_levels.split(",")]
    names = None if args.only is None else set(args.only.split(","))
    outlier_levels = [float(v) for v in args.outlier_levels.split(",")]
    if args.outliers_only:
        for level in outlier_levels:
            run_outliers(level, peers=args.outlier_peers == "yes")
        return
    print(
        f"{'cloud':<24} {'method':<26} {'surface':>7} {'rms/h':>7} {'vertex':>7} "
        f"{'time s':>8} {'/skrbf':>7}  setting"
    )
    rows = run(levels, args.shapes.split(","), shape_levels, args.shape_points, names)
    print("(surface: mean distance to the clean surface, smoothed / noisy; rms/h: RMS distance")
    print(" in units of h; vertex: mean distance to each point's clean position, smoothed /")
    print(" noisy; peers at their best grid setting by the surface ratio, * = at the grid edge)")
    if args.outliers:
        for level in outlier_levels:
            run_outliers(level, peers=args.outlier_peers == "yes")
    if args.rst:
        with open(args.rst, "w") as f:
            f.write(rst_table(rows) + "\n")


if __name__ == "__main__":
    main()
