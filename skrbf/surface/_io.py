"""Reading and writing point clouds: ``.xyz`` text and ``.ply``."""

import warnings
from pathlib import Path

import numpy as np

from .._files import atomic_write

__all__ = ["read_point_cloud", "write_point_cloud"]


def _plyfile():
    try:
        import plyfile
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "Reading and writing .ply files needs the optional 'plyfile' package: "
            "pip install 'skrbf[ply]'"
        ) from exc
    return plyfile


def _suffix(path):
    suffix = Path(path).suffix.lower()
    if suffix not in (".xyz", ".ply", ".txt"):
        raise ValueError(f"Unsupported point-cloud file {str(path)!r}: use .xyz (or .txt) or .ply.")
    return suffix


def _check_format(path):
    """The suffix of a point-cloud path, once it is known to be supported and readable.

    Raises ``ValueError`` for an unknown suffix and ``ImportError`` for
    ``.ply`` without ``plyfile``: what reading or writing ``path`` would
    raise first, checked before any work is done.
    """
    suffix = _suffix(path)
    if suffix == ".ply":
        _plyfile()
    return suffix


def read_point_cloud(path):
    """Read the points of a ``.xyz``/``.txt`` or ``.ply`` file.

    ``.xyz``: one point per line, the first three whitespace-separated
    numbers are x, y, z (further columns, e.g. normals, are ignored; lines
    starting with ``#`` are comments). ``.ply``: the ``x``, ``y``, ``z``
    properties of the ``vertex`` element (ASCII or binary; needs
    ``plyfile``).

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    ndarray of shape (n_points, 3)
        The coordinates as float64.

    Raises
    ------
    ValueError
        For an unknown file type; a file with no points; a line (``.xyz``)
        with fewer than three numbers, a field that is not a number, or a
        non-finite coordinate (the message names the file and line); a
        ``.ply`` file that cannot be parsed or whose ``vertex`` element has
        no ``x``, ``y``, ``z`` (or a non-finite one).
    OSError
        When the file is missing or cannot be read.
    ImportError
        For ``.ply`` without the optional ``plyfile`` package.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from skrbf.surface import read_point_cloud, write_point_cloud
    >>> path = os.path.join(tempfile.mkdtemp(), "cloud.xyz")
    >>> write_point_cloud(path, np.eye(3))
    >>> read_point_cloud(path)
    array([[1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 1.]])
    """
    suffix = _suffix(path)
    name = str(path)
    if suffix == ".ply":
        return _read_ply(path, name)
    return _read_xyz(path, name)


def _read_ply(path, name):
    plyfile = _plyfile()
    try:
        data = plyfile.PlyData.read(str(path))
    except (plyfile.PlyParseError, ValueError, EOFError) as exc:
        raise ValueError(f"{name!r} is not a readable PLY file: {exc}") from exc
    if "vertex" not in [e.name for e in data.elements]:
        raise ValueError(f"{name!r} has no 'vertex' element.")
    v = data["vertex"]
    have = [p.name for p in v.properties]
    missing = [c for c in ("x", "y", "z") if c not in have]
    if missing:
        raise ValueError(
            f"{name!r}: the 'vertex' element has no {', '.join(missing)} property "
            f"(it has {', '.join(have) or 'none'})."
        )
    pts = np.column_stack([np.asarray(v[c], dtype=np.float64) for c in ("x", "y", "z")])
    if pts.shape[0] == 0:
        raise ValueError(f"{name!r} contains no points.")
    bad = ~np.isfinite(pts)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(
            f"{name!r}: vertex {i} has a non-finite {'xyz'[j]} ({pts[i, j]!r}); "
            "points must be finite."
        )
    return pts


def _xyz_lines(path):
    """``(line_number, fields)`` of the data lines of a text file."""
    with open(path, encoding="utf-8", errors="strict") as f:
        for no, line in enumerate(f, start=1):
            text = line.split("#", 1)[0].strip()
            if text:
                yield no, text.split()


def _locate_xyz_problem(path, name):
    """Raise a ``ValueError`` naming the first bad line of a text point cloud."""
    try:
        for no, fields in _xyz_lines(path):
            if len(fields) < 3:
                raise ValueError(
                    f"{name!r}, line {no}: needs at least three numbers (x y z); "
                    f"got {len(fields)} field(s)."
                )
            for j, field in enumerate(fields[:3]):
                try:
                    value = float(field)
                except ValueError:
                    raise ValueError(
                        f"{name!r}, line {no}: {'xyz'[j]} is {field!r}, not a number."
                    ) from None
                if not np.isfinite(value):
                    raise ValueError(
                        f"{name!r}, line {no}: {'xyz'[j]} is {field!r}; points must be finite."
                    )
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{name!r} is not a text point cloud (not UTF-8 text: {exc.reason} at byte "
            f"{exc.start})."
        ) from None


def _read_xyz(path, name):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            pts = np.loadtxt(path, comments="#", ndmin=2, usecols=(0, 1, 2), encoding="utf-8")
    except ValueError:  # also UnicodeDecodeError: find the line and say what is wrong
        _locate_xyz_problem(path, name)
        raise  # pragma: no cover - the scan finds what loadtxt did not accept
    if pts.shape[0] == 0:
        raise ValueError(f"{name!r} contains no points (no non-comment lines).")
    if not np.all(np.isfinite(pts)):
        _locate_xyz_problem(path, name)
    return np.ascontiguousarray(pts, dtype=np.float64)


def write_point_cloud(path, points, normals=None):
    """Write points (and optionally normals) to ``.xyz``/``.txt`` or ``.ply``.

    The file is written atomically: to a temporary file in the same
    directory, which then replaces ``path`` in one rename. A failed write
    (disk full, file size limit, interruption) leaves ``path`` as it was and
    no temporary file behind, so writing over the file the points were read
    from is safe. ``.xyz`` holds each coordinate as its shortest round-trip
    decimal (Python's ``repr``), so :func:`read_point_cloud` gives back the
    same float64 values bit for bit.

    Parameters
    ----------
    path : str or path-like
        The file; its suffix chooses the format (``.ply`` is binary).
    points : array-like of shape (n_points, 3)
        Coordinates.
    normals : array-like of shape (n_points, 3), optional
        Unit normals, written as ``nx ny nz``.

    Raises
    ------
    ValueError
        For an unknown file type, arrays of the wrong shape, or NaN or
        infinite values.
    OSError
        When the directory does not exist or the write fails; ``path`` is
        then unchanged.
    ImportError
        For ``.ply`` without the optional ``plyfile`` package.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from skrbf.surface import write_point_cloud
    >>> path = os.path.join(tempfile.mkdtemp(), "cloud.xyz")
    >>> write_point_cloud(path, np.zeros((2, 3)))
    >>> open(path).read().splitlines()
    ['0.0 0.0 0.0', '0.0 0.0 0.0']
    >>> P = np.array([[4.5e6 + 0.1, 5.2e6 / 3, 123.456789012345678]])
    >>> write_point_cloud(path, P)
    >>> bool(np.array_equal(read_point_cloud(path), P))
    True
    """
    suffix = _suffix(path)
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must have shape (n_points, 3); got {P.shape}.")
    N = None
    if normals is not None:
        N = np.asarray(normals, dtype=np.float64)
        if N.shape != P.shape:
            raise ValueError(f"normals must have shape {P.shape}; got {N.shape}.")
    if not (np.all(np.isfinite(P)) and (N is None or np.all(np.isfinite(N)))):
        raise ValueError("points and normals must be finite (no NaN or infinity).")
    if suffix == ".ply":
        plyfile = _plyfile()
        names = ["x", "y", "z"] + (["nx", "ny", "nz"] if N is not None else [])
        arr = np.empty(P.shape[0], dtype=[(n, "f8") for n in names])
        for j, n in enumerate("xyz"):
            arr[n] = P[:, j]
        if N is not None:
            for j, n in enumerate(("nx", "ny", "nz")):
                arr[n] = N[:, j]
        ply = plyfile.PlyData([plyfile.PlyElement.describe(arr, "vertex")])
        with atomic_write(path, "wb") as f:
            ply.write(f)
        return
    table = P if N is None else np.hstack([P, N])
    with atomic_write(path) as f:
        _write_xyz(f, table)


def _write_xyz(f, table, chunk=20000):
    """Rows of shortest round-trip reprs: each float reads back bit-identical."""
    for start in range(0, table.shape[0], chunk):
        rows = table[start : start + chunk].tolist()
        f.write("".join(" ".join(map(repr, row)) + "\n" for row in rows))
