"""Point-cloud files: .xyz/.txt text and binary .ply."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import skrbf.surface._io as io_module
from skrbf.surface import read_point_cloud, write_point_cloud

try:
    import plyfile
except ImportError:  # the .xyz tests run without it
    plyfile = None
needs_plyfile = pytest.mark.skipif(plyfile is None, reason="needs the optional plyfile")


@pytest.fixture
def points():
    rng = np.random.default_rng(0)
    return rng.normal(scale=[1.0, 1e-3, 1e3], size=(57, 3))


@pytest.mark.parametrize("suffix", [".xyz", ".txt", ".XYZ"])
def test_text_round_trip(tmp_path, points, suffix):
    path = tmp_path / f"cloud{suffix}"
    write_point_cloud(path, points)
    back = read_point_cloud(path)
    assert back.shape == points.shape and back.dtype == np.float64
    np.testing.assert_array_equal(back, points)  # bit-identical
    lines = path.read_text().splitlines()
    assert len(lines) == 57 and all(len(line.split()) == 3 for line in lines)


def test_text_with_normals(tmp_path, points):
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    path = tmp_path / "cloud.xyz"
    write_point_cloud(str(path), points, normals=normals)
    table = np.loadtxt(path)
    assert table.shape == (57, 6)
    np.testing.assert_allclose(table[:, 3:], normals, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(read_point_cloud(path), points, rtol=1e-8)


def test_xyz_comments_and_extra_columns(tmp_path):
    path = tmp_path / "scan.xyz"
    path.write_text(
        "# exported by a scanner\n"
        "# x y z nx ny nz intensity\n"
        "1.5 2 3 0 0 1 0.25\n"
        "-4e-3 5 6.25 0 1 0 0.5\n"
        "  7\t8   9 1 0 0 0.75  \n"
    )
    np.testing.assert_array_equal(
        read_point_cloud(path), [[1.5, 2, 3], [-4e-3, 5, 6.25], [7, 8, 9]]
    )


def test_single_point_file(tmp_path):
    path = tmp_path / "one.xyz"
    path.write_text("1 2 3\n")
    np.testing.assert_array_equal(read_point_cloud(path), [[1.0, 2.0, 3.0]])


@needs_plyfile
@pytest.mark.parametrize("with_normals", [False, True])
def test_ply_round_trip(tmp_path, points, with_normals):
    normals = points / np.linalg.norm(points, axis=1, keepdims=True) if with_normals else None
    path = tmp_path / "cloud.ply"
    write_point_cloud(path, points, normals=normals)
    assert path.read_bytes().startswith(b"ply\nformat binary_")
    back = read_point_cloud(path)
    np.testing.assert_array_equal(back, points)  # float64: exact
    data = plyfile.PlyData.read(str(path))
    assert not data.text
    names = [p.name for p in data["vertex"].properties]
    assert names == (["x", "y", "z", "nx", "ny", "nz"] if with_normals else ["x", "y", "z"])
    if with_normals:
        v = data["vertex"]
        np.testing.assert_array_equal(np.column_stack([v["nx"], v["ny"], v["nz"]]), normals)


@needs_plyfile
def test_read_ascii_ply_with_faces(tmp_path):
    path = tmp_path / "mesh.ply"
    vertex = np.array(
        [(0, 0, 0), (1, 0, 0), (0, 1, 0)], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")]
    )
    face = np.array([([0, 1, 2],)], dtype=[("vertex_indices", "i4", (3,))])
    plyfile.PlyData(
        [plyfile.PlyElement.describe(vertex, "vertex"), plyfile.PlyElement.describe(face, "face")],
        text=True,
    ).write(str(path))
    back = read_point_cloud(path)
    assert back.dtype == np.float64
    np.testing.assert_array_equal(back, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


@needs_plyfile
def test_ply_without_vertex_element(tmp_path):
    path = tmp_path / "nothing.ply"
    el = np.array([(1.0,)], dtype=[("a", "f8")])
    plyfile.PlyData([plyfile.PlyElement.describe(el, "thing")]).write(str(path))
    with pytest.raises(ValueError, match="vertex"):
        read_point_cloud(path)


@pytest.mark.parametrize("name", ["cloud.obj", "cloud.csv", "cloud", "cloud.xyz.gz"])
def test_unknown_suffix(tmp_path, points, name):
    path = tmp_path / name
    with pytest.raises(ValueError, match="Unsupported point-cloud file"):
        write_point_cloud(path, points)
    path.write_text("1 2 3\n")
    with pytest.raises(ValueError, match="Unsupported point-cloud file"):
        read_point_cloud(path)


def test_too_few_columns(tmp_path):
    path = tmp_path / "flat.xyz"
    path.write_text("1 2\n3 4\n5 6\n")
    with pytest.raises(ValueError, match="at least three numbers"):
        read_point_cloud(path)


def test_write_bad_shapes(tmp_path, points):
    with pytest.raises(ValueError, match=r"points must have shape \(n_points, 3\)"):
        write_point_cloud(tmp_path / "a.xyz", points[:, :2])
    with pytest.raises(ValueError, match=r"points must have shape \(n_points, 3\)"):
        write_point_cloud(tmp_path / "a.ply", points.ravel())
    with pytest.raises(ValueError, match="normals must have shape"):
        write_point_cloud(tmp_path / "a.xyz", points, normals=points[:-1])


# ------------------------------------------------ exact text round trips (issue 10, item 2)
def test_xyz_round_trip_is_bit_identical_at_utm_coordinates(tmp_path):
    # 9 significant digits lost ~0.005 at 4.5e6; shortest repr loses nothing
    rng = np.random.default_rng(3)
    P = np.column_stack(
        [
            4.5e6 + rng.uniform(0, 1e3, 500),
            5.3e6 + rng.uniform(0, 1e3, 500),
            rng.uniform(100, 200, 500),
        ]
    )
    P[0] = [np.nextafter(4.5e6, 5e6), -0.0, 5e-324]  # neighbours, signed zero, subnormal
    normals = rng.normal(size=P.shape)
    path = tmp_path / "utm.xyz"
    write_point_cloud(path, P, normals=normals)
    back = read_point_cloud(path)
    assert np.array_equal(back, P)
    assert back.tobytes() == P.tobytes()  # bit for bit, the sign of zero included
    assert np.array_equal(np.loadtxt(path)[:, 3:], normals)


# ------------------------------------------------ clear read errors (issue 10)
@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"'.*empty\.xyz' contains no points"),
        ("# only a comment\n\n   \n", "contains no points"),
        ("1 2 3\n4 5 6\n7 8 nine\n", r"line 3: z is 'nine', not a number"),
        ("1 2 3\n# c\n4 5\n", r"line 3: needs at least three numbers \(x y z\); got 2"),
        ("1 2 3\n4 nan 6\n", r"line 2: y is 'nan'; points must be finite"),
        ("1 2 3\n4 5 6\n-inf 1 1\n", r"line 3: x is '-inf'; points must be finite"),
        # what float() takes and np.loadtxt does not: the same one-line message
        ("1 2 3\n4 5 6\n1_0 1 1\n", r"line 3: x is '1_0', not a number"),
        ("1 2 3\n4 \uff15 6\n", r"line 2: y is '\uff15', not a number"),
    ],
)
def test_bad_text_files_name_file_and_line(tmp_path, text, match):
    path = tmp_path / "empty.xyz"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError, match=match) as exc:
        read_point_cloud(path)
    assert str(path) in str(exc.value)


def test_utf8_byte_order_mark_is_skipped(tmp_path):
    path = tmp_path / "bom.xyz"
    path.write_bytes(b"\xef\xbb\xbf0.5 1 2\n3 4 5\n")
    np.testing.assert_array_equal(read_point_cloud(path), [[0.5, 1, 2], [3, 4, 5]])


def test_binary_garbage_as_xyz(tmp_path):
    path = tmp_path / "noise.xyz"
    path.write_bytes(bytes(range(128, 256)) * 4)
    with pytest.raises(ValueError, match="is not a text point cloud"):
        read_point_cloud(path)


def test_missing_file_is_an_oserror(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_point_cloud(tmp_path / "nope.xyz")


@needs_plyfile
def test_bad_ply_files(tmp_path):
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"\x00\xff not a ply header" * 20)
    with pytest.raises(ValueError, match="is not a readable PLY file"):
        read_point_cloud(garbage)
    truncated = tmp_path / "truncated.ply"
    truncated.write_bytes(
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n0 0 0\n1 1\n"
    )
    with pytest.raises(ValueError, match="is not a readable PLY file"):
        read_point_cloud(truncated)
    flat = tmp_path / "flat.ply"
    el = np.array([(1.0, 2.0)], dtype=[("x", "f8"), ("y", "f8")])
    plyfile.PlyData([plyfile.PlyElement.describe(el, "vertex")]).write(str(flat))
    with pytest.raises(ValueError, match="no z property"):
        read_point_cloud(flat)
    nan = tmp_path / "nan.ply"
    el = np.array([(1.0, 2.0, 3.0), (1.0, np.nan, 3.0)], dtype=[(c, "f8") for c in "xyz"])
    plyfile.PlyData([plyfile.PlyElement.describe(el, "vertex")]).write(str(nan))
    with pytest.raises(
        ValueError, match=r"vertex 1 has a non-finite y \(nan\); points must be finite"
    ):
        read_point_cloud(nan)


def test_write_rejects_non_finite(tmp_path, points):
    bad = points.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="must be finite"):
        write_point_cloud(tmp_path / "a.xyz", bad)
    assert not list(tmp_path.iterdir())


# ------------------------------------------------ atomic writes (issue 10, item 1)
def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("suffix", [".xyz", pytest.param(".ply", marks=needs_plyfile)])
def test_failed_write_keeps_the_original(tmp_path, points, monkeypatch, suffix):
    path = tmp_path / f"cloud{suffix}"
    write_point_cloud(path, points)
    before = _snapshot(tmp_path)

    def fail_mid_write(f, *args, **kwargs):
        f.write("0.5 0.25 " if suffix == ".xyz" else b"ply\nformat binary")
        raise OSError(28, "No space left on device")

    if suffix == ".xyz":
        monkeypatch.setattr(io_module, "_write_xyz", fail_mid_write)
    else:
        monkeypatch.setattr(plyfile.PlyData, "write", lambda self, f: fail_mid_write(f))
    with pytest.raises(OSError, match="No space left"):
        write_point_cloud(path, points + 1.0)
    assert _snapshot(tmp_path) == before  # byte-identical, and no temporary file


def test_write_into_missing_directory(tmp_path, points):
    with pytest.raises(FileNotFoundError):
        write_point_cloud(tmp_path / "missing" / "cloud.xyz", points)
    assert not list(tmp_path.iterdir())


_FSIZE_CHILD = textwrap.dedent(
    """
    import resource, signal, sys
    import numpy as np
    from skrbf.surface import read_point_cloud, write_point_cloud
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write then raises EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))  # as `ulimit -f 8`
    for path in sys.argv[1:]:
        points = read_point_cloud(path)
        try:
            write_point_cloud(path, points * 2.0)
        except OSError as exc:
            print("failed:", exc.strerror)
        else:
            print("written")
    """
)


@pytest.fixture(scope="module")
def file_size_runs(tmp_path_factory):
    """The issue's reproduction, writing over the input under `ulimit -f 8`.

    One child process (one import of skrbf) writes over a cloud of each
    format, each in its own directory: ``{suffix: (files before, the
    child's line, files after)}``.
    """
    suffixes = [".xyz"] + ([".ply"] if plyfile is not None else [])
    rng = np.random.default_rng(0)
    paths, before = {}, {}
    for suffix in suffixes:
        folder = tmp_path_factory.mktemp(f"fsize{suffix[1:]}")
        paths[suffix] = folder / f"cloud{suffix}"
        write_point_cloud(paths[suffix], 4.5e6 + rng.uniform(size=(800, 3)))
        before[suffix] = _snapshot(folder)
    env = dict(os.environ, PYTHONPATH=_package_root())
    proc = subprocess.run(
        [sys.executable, "-c", _FSIZE_CHILD, *map(str, paths.values())],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == len(suffixes), proc.stdout
    return {
        suffix: (before[suffix], line.strip(), _snapshot(paths[suffix].parent))
        for suffix, line in zip(suffixes, lines, strict=True)
    }


@pytest.mark.skipif(not hasattr(os, "fork") or sys.platform == "darwin", reason="POSIX rlimits")
@pytest.mark.parametrize("suffix", [".xyz", pytest.param(".ply", marks=needs_plyfile)])
def test_file_size_limit_leaves_input_intact(file_size_runs, suffix):
    before, line, after = file_size_runs[suffix]
    assert len(before[f"cloud{suffix}"]) > 8192
    assert line == "failed: File too large"
    assert after == before


def _package_root():
    import skrbf

    return os.path.dirname(os.path.dirname(os.path.abspath(skrbf.__file__)))


# ------------------------------------------------ other vertex properties (issue 12)
_ODD_TYPES = [
    ("red", "u1"),
    ("green", "u1"),
    ("blue", "u1"),
    ("intensity", "f4"),
    ("label", "i4"),
    ("ring", "u2"),
    ("flag", "i1"),
    ("count", "u4"),
    ("offset", "i2"),
    ("gps_time", "f8"),
]


def _odd_vertices(n=40, byte_order="<"):
    """A vertex table with every scalar PLY type, extreme values included."""
    rng = np.random.default_rng(5)
    fields = [("x", "f4"), ("red", "u1"), ("y", "f4"), ("z", "f4")] + _ODD_TYPES[1:]
    arr = np.empty(n, dtype=[(k, byte_order + t) for k, t in fields])
    for k, t in fields:
        dt = np.dtype(t)
        if dt.kind == "f":
            arr[k] = rng.normal(scale=100.0, size=n)
        else:
            info = np.iinfo(dt)
            arr[k] = rng.integers(info.min, info.max, size=n, endpoint=True)
            arr[k][:2] = [info.min, info.max]
    arr["intensity"][3] = np.nan  # properties are written as they are
    return arr


def _expected_properties(arr):
    return {k: arr[k] for k in arr.dtype.names if k not in ("x", "y", "z")}


def _assert_same_properties(got, expected):
    assert list(got) == list(expected)  # names, in file order
    for k, v in expected.items():
        assert got[k].dtype == v.dtype.newbyteorder("="), k
        assert got[k].dtype.isnative
        assert got[k].shape == v.shape
        np.testing.assert_array_equal(got[k], v, err_msg=k)  # NaN == NaN here


@needs_plyfile
@pytest.mark.parametrize(
    ("text", "byte_order"), [(True, "<"), (False, "<"), (False, ">")], ids=["ascii", "le", "be"]
)
def test_ply_properties_round_trip(tmp_path, text, byte_order):
    arr = _odd_vertices(byte_order=byte_order)
    face = np.array([([0, 1, 2],), ([1, 2, 3],)], dtype=[("vertex_indices", "i4", (3,))])
    src = tmp_path / "scan.ply"
    plyfile.PlyData(
        [plyfile.PlyElement.describe(arr, "vertex"), plyfile.PlyElement.describe(face, "face")],
        text=text,
        byte_order=byte_order if not text else "=",
    ).write(str(src))
    header = {True: b"ascii", "<": b"binary_little_endian", ">": b"binary_big_endian"}
    assert src.read_bytes().startswith(b"ply\nformat " + header[text or byte_order])
    points, properties = read_point_cloud(src, return_properties=True)
    assert points.dtype == np.float64
    np.testing.assert_array_equal(points, np.column_stack([arr["x"], arr["y"], arr["z"]]))
    expected = _expected_properties(arr)
    assert list(properties) == [k for k in arr.dtype.names if k not in "xyz"]
    _assert_same_properties(properties, expected)
    np.testing.assert_array_equal(read_point_cloud(src), points)  # points alone: the same

    dst = tmp_path / "copy.ply"
    write_point_cloud(dst, points, properties=properties)
    data = plyfile.PlyData.read(str(dst))
    assert [e.name for e in data.elements] == ["vertex"]  # faces are not written
    assert [p.name for p in data["vertex"].properties] == ["x", "y", "z", *expected]
    back, back_properties = read_point_cloud(dst, return_properties=True)
    np.testing.assert_array_equal(back, points)
    _assert_same_properties(back_properties, expected)


@needs_plyfile
def test_ply_normals_then_properties(tmp_path, points):
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    rgb = {c: np.arange(57, dtype=np.uint8) + i for i, c in enumerate(("red", "green", "blue"))}
    path = tmp_path / "cloud.ply"
    write_point_cloud(path, points, normals=normals, properties=rgb)
    data = plyfile.PlyData.read(str(path))
    assert [p.name for p in data["vertex"].properties] == [
        *("x", "y", "z", "nx", "ny", "nz", "red", "green", "blue")
    ]
    back, properties = read_point_cloud(path, return_properties=True)
    np.testing.assert_array_equal(back, points)
    assert list(properties) == ["nx", "ny", "nz", "red", "green", "blue"]
    np.testing.assert_array_equal(
        np.column_stack([properties[c] for c in ("nx", "ny", "nz")]), normals
    )
    for c in ("red", "green", "blue"):
        assert properties[c].dtype == np.uint8
        np.testing.assert_array_equal(properties[c], rgb[c])
    # the normals read back as properties can be written back as properties ...
    write_point_cloud(path, back, properties=properties)
    again, again_properties = read_point_cloud(path, return_properties=True)
    np.testing.assert_array_equal(again, points)
    _assert_same_properties(again_properties, properties)
    # ... but not together with new normals
    with pytest.raises(ValueError, match="property 'nx' clashes with the coordinates or nx"):
        write_point_cloud(path, back, normals=normals, properties=properties)


@needs_plyfile
def test_empty_properties_and_none_are_the_same(tmp_path, points):
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    write_point_cloud(a, points)
    write_point_cloud(b, points, properties={})
    assert a.read_bytes() == b.read_bytes()
    assert read_point_cloud(a, return_properties=True)[1] == {}


def test_xyz_has_no_properties(tmp_path, points):
    path = tmp_path / "cloud.xyz"
    path.write_text("1 2 3 0.5 7\n4 5 6 0.25 8\n")
    got, properties = read_point_cloud(path, return_properties=True)
    np.testing.assert_array_equal(got, [[1, 2, 3], [4, 5, 6]])
    assert properties == {}


def test_properties_cannot_go_to_xyz(tmp_path, points):
    with pytest.raises(ValueError, match=r"properties \(intensity\) can only be written to \.ply"):
        write_point_cloud(tmp_path / "a.xyz", points, properties={"intensity": points[:, 0]})
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("properties", "error", "match"),
    [
        ({"x": np.zeros(57)}, ValueError, "property 'x' clashes with the coordinates"),
        ({"a b": np.zeros(57)}, ValueError, "property name 'a b' cannot be stored in PLY"),
        ({"": np.zeros(57)}, ValueError, "property name '' cannot be stored"),
        ({"café": np.zeros(57)}, ValueError, "cannot be stored in PLY"),
        ({"a": np.zeros(56)}, ValueError, r"property 'a' must have shape \(57,\).*got \(56,\)"),
        ({"a": np.zeros((57, 3))}, ValueError, r"must have shape \(57,\)"),
        ({"a": np.arange(57)}, ValueError, "property 'a' has dtype int64, which PLY does not"),
        ({"a": np.ones(57, bool)}, ValueError, "dtype bool, which PLY does not store"),
        ({"a": np.ones(57, np.float16)}, ValueError, "dtype float16"),
        ({"a": np.array(["s"] * 57)}, ValueError, "dtype <U1, which PLY does not store"),
        ({"a": np.array([None] * 57)}, ValueError, "dtype object"),
        ({1: np.zeros(57)}, TypeError, "property names must be strings; got 1"),
        ([("a", np.zeros(57))], TypeError, "properties must be a dict of name -> array; got list"),
    ],
)
def test_bad_properties(tmp_path, points, properties, error, match):
    pytest.importorskip("plyfile")
    with pytest.raises(error, match=match):
        write_point_cloud(tmp_path / "a.ply", points, properties=properties)
    assert not list(tmp_path.iterdir())


@needs_plyfile
def test_nx_property_without_normals_is_fine(tmp_path, points):
    path = tmp_path / "a.ply"
    write_point_cloud(path, points, properties={"nx": np.ones(57)})
    assert list(read_point_cloud(path, return_properties=True)[1]) == ["nx"]


@needs_plyfile
def test_big_endian_properties_are_written_as_they_are(tmp_path, points):
    values = np.arange(57, dtype=">i4") - 20
    path = tmp_path / "a.ply"
    write_point_cloud(path, points, properties={"label": values})
    got = read_point_cloud(path, return_properties=True)[1]["label"]
    assert got.dtype == np.dtype("i4") and got.dtype.isnative
    np.testing.assert_array_equal(got, values)


@needs_plyfile
def test_vertex_list_property_is_rejected_clearly(tmp_path):
    path = tmp_path / "lists.ply"
    vertex = np.empty(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("tags", "O")])
    vertex["x"], vertex["y"], vertex["z"] = [0, 1, 0], [0, 0, 1], [0, 0, 0]
    vertex["tags"] = [np.array([1, 2], "i4"), np.array([5, 6, 7], "i4"), np.array([3], "i4")]
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")], text=True).write(str(path))
    np.testing.assert_array_equal(read_point_cloud(path), [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(ValueError, match="vertex property 'tags' is a list property") as exc:
        read_point_cloud(path, return_properties=True)
    assert str(path) in str(exc.value)
