"""Point clouds sampled on surfaces whose exact distance is known: sphere, torus, cap."""

from functools import partial
from numbers import Integral, Real

import numpy as np
from sklearn.utils import Bunch, check_random_state
from sklearn.utils._param_validation import Interval, StrOptions, validate_params

__all__ = ["make_surface_cloud"]

# The shapes' sizes, in one place (the docstring states them)
_SPHERE_RADIUS = 1.0
_TORUS_RADII = (1.0, 0.3)  # major (centre of the tube), minor (tube)
_CAP_ANGLE = np.pi / 3  # polar angle of the cap's boundary circle, from +z
_X_EXTENT = {  # half the width in x: the uneven density grows over [-extent, extent]
    "sphere": _SPHERE_RADIUS,
    "torus": sum(_TORUS_RADII),
    "cap": _SPHERE_RADIUS * np.sin(_CAP_ANGLE),
}


def _sphere_distance(points):
    return np.abs(np.linalg.norm(points, axis=1) - _SPHERE_RADIUS)


def _torus_distance(points):
    major, minor = _TORUS_RADII
    rho = np.hypot(points[:, 0], points[:, 1])
    return np.abs(np.hypot(rho - major, points[:, 2]) - minor)


def _cap_distance(points):
    r = np.linalg.norm(points, axis=1)
    rho = np.hypot(points[:, 0], points[:, 1])
    # inside the cone of the cap: the nearest point of the sphere is on the cap; outside
    # it, the nearest point of the cap is the boundary circle's point at the same azimuth
    inside = points[:, 2] >= np.cos(_CAP_ANGLE) * r
    to_sphere = np.abs(r - _SPHERE_RADIUS)
    to_circle = np.hypot(
        rho - _SPHERE_RADIUS * np.sin(_CAP_ANGLE),
        points[:, 2] - _SPHERE_RADIUS * np.cos(_CAP_ANGLE),
    )
    return np.where(inside, to_sphere, to_circle)


def _distance(shape, points):
    """Distance from each of ``points`` (m, 3) to the exact surface of ``shape``."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must have shape (n_points, 3); got {P.shape}.")
    return {"sphere": _sphere_distance, "torus": _torus_distance, "cap": _cap_distance}[shape](P)


def _unit_vectors(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _sample(shape, n, rng):
    """``n`` points uniform by area on ``shape``, and their outward unit normals."""
    if shape == "sphere":
        normals = _unit_vectors(rng, n)
        return _SPHERE_RADIUS * normals, normals
    if shape == "cap":
        cos_theta = rng.uniform(np.cos(_CAP_ANGLE), 1.0, n)  # uniform in z: uniform by area
        phi = rng.uniform(0.0, 2 * np.pi, n)
        sin_theta = np.sqrt(1.0 - cos_theta**2)
        normals = np.column_stack([sin_theta * np.cos(phi), sin_theta * np.sin(phi), cos_theta])
        return _SPHERE_RADIUS * normals, normals
    major, minor = _TORUS_RADII  # area element (major + minor cos v) du dv: rejection
    u, v = np.empty(0), np.empty(0)
    while u.size < n:
        uu, vv = rng.uniform(0.0, 2 * np.pi, (2, 2 * n))
        keep = rng.uniform(0.0, major + minor, 2 * n) < major + minor * np.cos(vv)
        u, v = np.concatenate([u, uu[keep]]), np.concatenate([v, vv[keep]])
    u, v = u[:n], v[:n]
    normals = np.column_stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)])
    centre = np.column_stack([major * np.cos(u), major * np.sin(u), np.zeros(n)])
    return centre + minor * normals, normals


@validate_params(
    {
        "shape": [StrOptions({"sphere", "torus", "cap"})],
        "n_points": [Interval(Integral, 2, None, closed="left")],
        "density_ratio": [Interval(Real, 1, None, closed="left")],
        "random_state": ["random_state"],
    },
    prefer_skip_nested_validation=True,
)
def make_surface_cloud(shape, n_points=10000, *, density_ratio=1.0, random_state=None):
    """Points sampled on a surface whose exact distance function is known.

    Three shapes, to measure point-cloud smoothing against the true
    surface (add noise with :func:`add_noise`):

    - ``"sphere"``: the unit sphere (closed, constant curvature).
    - ``"torus"``: the torus about the z axis with major radius 1 (the
      centre of the tube) and minor radius 0.3 (the tube): closed, with
      positive, negative and zero Gaussian curvature.
    - ``"cap"``: the part of the unit sphere within 60 degrees of the +z
      axis, a surface **with a boundary** (the circle at ``z = 0.5``).

    Points are uniform by area, or, with ``density_ratio > 1``, their
    density grows linearly along x, from one side of the shape to the
    other, by that factor (uneven density, as in real scans).

    Parameters
    ----------
    shape : {"sphere", "torus", "cap"}
        The surface.
    n_points : int, default=10000
        Number of points, at least 2.
    density_ratio : float, default=1.0
        Density at the largest x over density at the smallest x, at least
        1 (1: uniform by area).
    random_state : int, RandomState instance or None, default=None
        Seed or generator; pass an int for reproducible output. See
        :func:`sklearn.utils.check_random_state`.

    Returns
    -------
    cloud : :class:`~sklearn.utils.Bunch`
        With ``points`` (ndarray of shape (n_points, 3)), points on the
        surface; ``normals`` (ndarray of shape (n_points, 3)), the exact
        outward unit normals there; ``distance``, a function taking an array
        of shape (m, 3) and returning the distance of each row to the
        surface (exact, to rounding; for ``"cap"`` the distance to the cap
        itself, which beyond its boundary is the distance to the boundary
        circle); ``shape``; and ``DESCR``.

    Raises
    ------
    ValueError
        For an unknown ``shape``, ``n_points`` below 2, ``density_ratio``
        below 1, or a bad ``random_state`` (scikit-learn's
        ``InvalidParameterError``, a ``ValueError``, names the parameter).

    See Also
    --------
    add_noise : Gaussian noise in units of the point spacing.
    load_bunny : A scanned surface, with its mesh.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf.datasets import add_noise, make_surface_cloud
    >>> torus = make_surface_cloud("torus", 2000, random_state=0)
    >>> torus.points.shape, float(torus.distance(torus.points).max()) < 1e-12
    ((2000, 3), True)
    >>> noisy = add_noise(torus.points, 1.0, random_state=0)
    >>> bool(torus.distance(noisy).mean() > 0)
    True
    >>> cap = make_surface_cloud("cap", 500, random_state=0)
    >>> bool(cap.points[:, 2].min() >= 0.5)
    True
    >>> float(cap.distance([[0.0, 0.0, -1.0]])[0])  # the south pole: to the boundary
    1.7320508075688772
    """
    rng = check_random_state(random_state)
    if density_ratio == 1:
        points, normals = _sample(shape, n_points, rng)
    else:  # thin a uniform sample: keep a point with probability growing linearly in x
        kept_p, kept_n, count = [], [], 0
        while count < n_points:
            p, nrm = _sample(shape, 2 * n_points, rng)
            t = (p[:, 0] / _X_EXTENT[shape] + 1) / 2
            keep = rng.uniform(0.0, density_ratio, p.shape[0]) < 1 + (density_ratio - 1) * t
            kept_p.append(p[keep])
            kept_n.append(nrm[keep])
            count += int(keep.sum())
        points = np.concatenate(kept_p)[:n_points]
        normals = np.concatenate(kept_n)[:n_points]
    descr = {
        "sphere": "the unit sphere",
        "torus": f"the torus of major radius {_TORUS_RADII[0]} and minor radius {_TORUS_RADII[1]}",
        "cap": "the unit sphere's cap within 60 degrees of +z (boundary circle at z = 0.5)",
    }[shape]
    density = "uniform by area" if density_ratio == 1 else f"density ratio {density_ratio:g} in x"
    return Bunch(
        points=np.ascontiguousarray(points),
        normals=np.ascontiguousarray(normals),
        distance=partial(_distance, shape),
        shape=shape,
        DESCR=f"{n_points} points on {descr}, {density}.",
    )
