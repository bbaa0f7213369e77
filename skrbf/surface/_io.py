"""Reading and writing point clouds: ``.xyz`` text and ``.ply``."""

import re
import warnings
from collections.abc import Mapping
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


def read_point_cloud(path, return_properties=False):
    """Read the points of a ``.xyz``/``.txt`` or ``.ply`` file.

    ``.xyz``: UTF-8 text (a byte-order mark is skipped), one point per
    line, the first three whitespace-separated numbers (ASCII decimal, as
    ``np.loadtxt`` reads them) are x, y, z (further columns, e.g. normals,
    are ignored; lines starting with ``#`` are comments). ``.ply``: the ``x``, ``y``, ``z``
    properties of the ``vertex`` element (ASCII or binary; needs
    ``plyfile``); other elements (``face``, ``edge``, ...) are not read.

    Parameters
    ----------
    path : str or path-like
        The file.
    return_properties : bool, default=False
        Also return the other properties of the ``vertex`` element (colours,
        intensity, normals, labels, ...).

    Returns
    -------
    points : ndarray of shape (n_points, 3)
        The coordinates as float64.
    properties : dict of str to ndarray of shape (n_points,)
        Only with ``return_properties=True``: every ``vertex`` property
        other than ``x``, ``y``, ``z``, in file order, each with the dtype
        the file stores (``uint8`` colours stay ``uint8``, in native byte
        order). Always empty for ``.xyz``/``.txt`` (their columns have no
        names).

    Raises
    ------
    ValueError
        For an unknown file type; a file with no points; a line (``.xyz``)
        with fewer than three numbers, a field that is not a number, or a
        non-finite coordinate (the message names the file and line); a
        ``.ply`` file that cannot be parsed or whose ``vertex`` element has
        no ``x``, ``y``, ``z`` (or a non-finite one); with
        ``return_properties=True``, a ``vertex`` list property (one list of
        values per point), which the properties cannot hold.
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

    The other vertex properties of a PLY file come back with their dtypes:

    >>> path = os.path.join(tempfile.mkdtemp(), "cloud.ply")
    >>> red = np.array([255, 0, 7], dtype=np.uint8)
    >>> write_point_cloud(path, np.eye(3), properties={"red": red})
    >>> points, properties = read_point_cloud(path, return_properties=True)
    >>> properties
    {'red': array([255,   0,   7], dtype=uint8)}
    """
    suffix = _suffix(path)
    name = str(path)
    if suffix == ".ply":
        points, properties = _read_ply(path, name, return_properties)
    else:
        points, properties = _read_xyz(path, name), {}
    return (points, properties) if return_properties else points


def _read_ply(path, name, return_properties):
    plyfile = _plyfile()
    try:
        data = plyfile.PlyData.read(str(path))
    except (plyfile.PlyParseError, ValueError, EOFError) as exc:
        raise ValueError(f"{name!r} is not a readable PLY file: {exc}") from exc
    if "vertex" not in [e.name for e in data.elements]:
        raise ValueError(f"{name!r} has no 'vertex' element.")
    v = data["vertex"]
    have = [p.name for p in v.properties]
    missing = [c for c in _XYZ if c not in have]
    if missing:
        raise ValueError(
            f"{name!r}: the 'vertex' element has no {', '.join(missing)} property "
            f"(it has {', '.join(have) or 'none'})."
        )
    pts = np.column_stack([np.asarray(v[c], dtype=np.float64) for c in _XYZ])
    if pts.shape[0] == 0:
        raise ValueError(f"{name!r} contains no points.")
    bad = ~np.isfinite(pts)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(
            f"{name!r}: vertex {i} has a non-finite {'xyz'[j]} ({float(pts[i, j])!r}); "
            "points must be finite."
        )
    properties = {}
    if return_properties:
        for prop in v.properties:
            if prop.name in _XYZ:
                continue
            if isinstance(prop, plyfile.PlyListProperty):
                raise ValueError(
                    f"{name!r}: the vertex property {prop.name!r} is a list property (a list "
                    "of values per point); only scalar vertex properties can be returned."
                )
            values = np.asarray(v[prop.name])
            properties[prop.name] = np.ascontiguousarray(
                values, dtype=values.dtype.newbyteorder("=")
            )
    return pts, properties


#: Text files are UTF-8; a byte-order mark at the start is skipped.
_TEXT_ENCODING = "utf-8-sig"

#: A number as ``np.loadtxt`` reads it: ASCII decimal digits, an optional
#: exponent, or inf/nan (Python's ``float`` also takes ``1_0`` and non-ASCII
#: digits, which ``loadtxt`` refuses).
_NUMBER = re.compile(
    r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf(?:inity)?|nan)",
    re.IGNORECASE | re.ASCII,
)


def _xyz_lines(path):
    """``(line_number, fields)`` of the data lines of a text file."""
    with open(path, encoding=_TEXT_ENCODING, errors="strict") as f:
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
                if _NUMBER.fullmatch(field) is None:
                    raise ValueError(f"{name!r}, line {no}: {'xyz'[j]} is {field!r}, not a number.")
                value = float(field)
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
            pts = np.loadtxt(
                path, comments="#", ndmin=2, usecols=(0, 1, 2), encoding=_TEXT_ENCODING
            )
    except ValueError:  # also UnicodeDecodeError: find the line and say what is wrong
        _locate_xyz_problem(path, name)
        raise  # pragma: no cover - the scan finds what loadtxt did not accept
    if pts.shape[0] == 0:
        raise ValueError(f"{name!r} contains no points (no non-comment lines).")
    if not np.all(np.isfinite(pts)):
        _locate_xyz_problem(path, name)
    return np.ascontiguousarray(pts, dtype=np.float64)


def write_point_cloud(path, points, normals=None, *, properties=None):
    """Write points (and optionally normals and properties) to ``.xyz``/``.txt`` or ``.ply``.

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
        The file; its suffix chooses the format. ``.ply`` is binary (little
        endian), with the ``vertex`` properties ``x, y, z`` (float64), then
        ``nx, ny, nz`` (float64) if ``normals`` is given, then
        ``properties`` in their order. ``.xyz``/``.txt`` has one line per
        point: ``x y z``, followed by ``nx ny nz`` (three more columns) if
        ``normals`` is given.
    points : array-like of shape (n_points, 3)
        Coordinates.
    normals : array-like of shape (n_points, 3), optional
        Unit normals, written as ``nx ny nz``.
    properties : dict of str to array-like of shape (n_points,), optional
        Further ``vertex`` properties (``.ply`` only), e.g. what
        ``read_point_cloud(..., return_properties=True)`` returned. Each
        keeps its dtype, which must be one PLY stores: ``int8``, ``uint8``,
        ``int16``, ``uint16``, ``int32``, ``uint32``, ``float32`` or
        ``float64`` (convert others first, e.g. ``labels.astype(np.int32)``).
        Values are written as they are (a NaN intensity stays NaN).

    Raises
    ------
    ValueError
        For an unknown file type, arrays of the wrong shape, NaN or
        infinite points or normals; ``properties`` for a ``.xyz`` file, a
        property named ``x``, ``y`` or ``z`` (or ``nx``, ``ny``, ``nz``
        together with ``normals``), a name PLY cannot hold (empty, or with
        spaces or non-ASCII characters), a property of the wrong shape or of
        a dtype PLY does not store.
    TypeError
        When ``properties`` is not a mapping, or a name is not a string.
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
    >>> write_point_cloud(path, np.zeros((1, 3)), normals=[[0.0, 0.0, 1.0]])
    >>> open(path).read().splitlines()
    ['0.0 0.0 0.0 0.0 0.0 1.0']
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
    props = _check_properties(properties, P.shape[0], with_normals=N is not None)
    if props and suffix != ".ply":
        raise ValueError(
            f"properties ({', '.join(props)}) can only be written to .ply; "
            f"{str(path)!r} is a text point cloud (x y z, and nx ny nz with normals)."
        )
    if suffix == ".ply":
        plyfile = _plyfile()
        columns = dict(zip(_XYZ, P.T, strict=True))
        if N is not None:
            columns.update(zip(_NXYZ, N.T, strict=True))
        columns.update(props)
        arr = np.empty(P.shape[0], dtype=[(k, c.dtype.str) for k, c in columns.items()])
        for k, c in columns.items():
            arr[k] = c
        ply = plyfile.PlyData([plyfile.PlyElement.describe(arr, "vertex")], byte_order="<")
        with atomic_write(path, "wb") as f:
            ply.write(f)
        return
    table = P if N is None else np.hstack([P, N])
    with atomic_write(path) as f:
        _write_xyz(f, table)


_XYZ = ("x", "y", "z")
_NXYZ = ("nx", "ny", "nz")
_PLY_DTYPES = tuple(np.dtype(t) for t in ("i1", "u1", "i2", "u2", "i4", "u4", "f4", "f8"))


def _check_properties(properties, n_points, *, with_normals):
    """``properties`` as a dict name -> (n_points,) little-endian array of a PLY dtype."""
    if properties is None:
        return {}
    if not isinstance(properties, Mapping):
        raise TypeError(
            f"properties must be a dict of name -> array; got {type(properties).__name__}."
        )
    reserved = _XYZ + (_NXYZ if with_normals else ())
    out = {}
    for key, value in properties.items():
        if not isinstance(key, str):
            raise TypeError(f"property names must be strings; got {key!r}.")
        if key in reserved:
            also = " or nx, ny, nz when normals are given" if with_normals else ""
            raise ValueError(
                f"property {key!r} clashes with the coordinates{also}: pass points "
                "(and normals) separately, or rename the property."
            )
        if not key or not key.isascii() or not key.isprintable() or any(c.isspace() for c in key):
            raise ValueError(
                f"property name {key!r} cannot be stored in PLY: names must be non-empty "
                "printable ASCII without spaces."
            )
        arr = np.asarray(value)
        if arr.shape != (n_points,):
            raise ValueError(
                f"property {key!r} must have shape ({n_points},), one value per point; "
                f"got {arr.shape}."
            )
        dtype = arr.dtype.newbyteorder("=") if arr.dtype.kind in "iuf" else arr.dtype
        if dtype not in _PLY_DTYPES:
            raise ValueError(
                f"property {key!r} has dtype {arr.dtype}, which PLY does not store; use one "
                "of int8, uint8, int16, uint16, int32, uint32, float32, float64 "
                "(e.g. values.astype(np.int32))."
            )
        out[key] = np.ascontiguousarray(arr, dtype=dtype.newbyteorder("<"))
    return out


def _write_xyz(f, table, chunk=20000):
    """Rows of shortest round-trip reprs: each float reads back bit-identical."""
    for start in range(0, table.shape[0], chunk):
        rows = table[start : start + chunk].tolist()
        f.write("".join(" ".join(map(repr, row)) + "\n" for row in rows))
