"""The ``skrbf`` command line: demo, paper, smooth; ``python -m skrbf``."""

import re
import subprocess
import sys

import numpy as np
import pytest

from skrbf.cli import main
from skrbf.surface import LocalTPSSmoother, read_point_cloud, write_point_cloud


def cli_env():
    """The environment for ``python -m skrbf``: this checkout's package first."""
    import os

    import skrbf

    root = os.path.dirname(os.path.dirname(os.path.abspath(skrbf.__file__)))
    return dict(os.environ, PYTHONPATH=root)


def test_demo(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "300 points, noise sd 0.1" in out
    rows = [
        line.split()
        for line in out.splitlines()
        if re.match(r"^\s*[0-9.e-]+\s+[0-9.]+\s+[0-9.]+$", line)
    ]
    assert [float(r[0]) for r in rows] == [0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0]
    train = [float(r[1]) for r in rows]
    true = [float(r[2]) for r in rows]
    assert train[0] == 0.0  # rho = 0 interpolates
    assert np.all(np.diff(train) >= 0)
    # some rho > 0 is closer to the truth than interpolation, and the last line says which
    assert min(true[1:]) < true[0]
    best = rows[int(np.argmin(true))][0]
    assert out.splitlines()[-1] == (
        f"rho = 0 interpolates (zero training error); rho = {best} is closest to the truth: "
        "smoothing helps."
    )


def test_demo_options(capsys):
    assert main(["demo", "--n-samples", "80", "--noise", "0.3", "--seed", "2"]) == 0
    assert "80 points, noise sd 0.3" in capsys.readouterr().out


def test_demo_without_noise_says_interpolation_is_closest(capsys):
    # the conclusion follows the table: without noise rho = 0 is the closest
    assert main(["demo", "--n-samples", "100", "--noise", "0"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[-1].endswith("rho = 0 is closest to the truth here.")


def test_python_m_skrbf_demo():
    proc = subprocess.run(
        [sys.executable, "-m", "skrbf", "demo", "--n-samples", "100"],
        capture_output=True,
        text=True,
        timeout=120,
        env=cli_env(),
    )
    assert proc.returncode == 0, proc.stderr
    assert "training MAE" in proc.stdout


def test_no_command_is_an_error(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert (
        err == "skrbf: error: the following arguments are required: COMMAND (see 'skrbf --help')\n"
    )


PAPER_ARGS = ["--points", "40", "--neighbors", "15", "--bootstraps", "5", "--noise", "0,1"]


def _run_module(*args):
    proc = subprocess.run(
        [sys.executable, "-m", "skrbf", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=cli_env(),
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _check_paper_output(outdir, out):
    assert "Stanford bunny" in out
    for reading in ("sample", "all"):
        folder = outdir / f"model-{reading}"
        names = sorted(p.name for p in folder.iterdir())
        expect = ["fig2_error_curves.png", "tables.md"]
        for level in ("0.0", "1.0"):
            expect += [f"errors_noise{level}_paper.csv", f"errors_noise{level}_data-driven.csv"]
            expect.append(f"fig_surfaces_noise{level}.png")
        assert names == sorted(expect)
        assert f"wrote {len(expect)} files to {folder}/" in out
        md = (folder / "tables.md").read_text()
        assert "## Table 1: h for each noise level" in md
        assert "## Table 2 (paper grid): noise level 0.0" in md
        assert "## Table 3 (data-driven grid): noise level 1.0" in md
    assert "40 points, k = 15 neighbors among the selected points" in out
    assert "40 points, k = 15 neighbors among all vertices" in out
    assert out.count("(errors in units of h; * marks the chosen rho)") == 2
    # the summary marks, per level, the minimum of the CSV's bootstrap LOO column
    summary = out.split("neighbors among all vertices")[1]
    rows = [line for line in summary.splitlines() if re.match(r"^  [0-9][0-9.e-]* ", line)]
    assert len(rows) == 14
    for col, level in enumerate(("0.0", "1.0")):
        table = np.loadtxt(
            outdir / "model-all" / f"errors_noise{level}_paper.csv", delimiter=",", skiprows=1
        )
        starred = [j for j, row in enumerate(rows) if row.split()[2 + 2 * col].endswith("*")]
        assert starred == [int(np.argmin(table[:, 2]))]


def test_paper_subprocess(tmp_path):
    pytest.importorskip("matplotlib")
    out = _run_module("paper", str(tmp_path), *PAPER_ARGS)
    _check_paper_output(tmp_path, out)


def test_paper_in_process(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    import skrbf.cli._paper  # noqa: F401  (as any user of run_study, or a first call, does)

    assert main(["paper", str(tmp_path), *PAPER_ARGS]) == 0
    _check_paper_output(tmp_path, capsys.readouterr().out)


def test_paper_local_frame_one_reading(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    argv = [
        "paper",
        str(tmp_path),
        "--points",
        "30",
        "--neighbors",
        "12",
        "--bootstraps",
        "3",
        "--noise",
        "0.5",
        "--neighbor-pool",
        "all",
        "--frame",
        "local",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["local-all"]
    assert "local frames" in out
    assert (tmp_path / "local-all" / "tables.md").is_file()


def _noisy_height_field(n, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, size=(n, 2))
    clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    return clean, clean + rng.normal(scale=0.02, size=clean.shape)


def test_smooth_xyz_to_ply(tmp_path, capsys):
    pytest.importorskip("plyfile")
    _, noisy = _noisy_height_field(300)
    src, dst = tmp_path / "in.xyz", tmp_path / "out.ply"
    write_point_cloud(src, noisy)
    assert main(["smooth", str(src), str(dst), "--neighbors", "15", "--bootstraps", "5"]) == 0
    out = capsys.readouterr().out
    smoothed = read_point_cloud(dst)
    assert smoothed.shape == (300, 3)
    ref = LocalTPSSmoother(n_neighbors=15, n_bootstraps=5, random_state=0).fit(noisy)
    assert f"Smoothed 300 points from {src} with k = {_k_said(ref, 15)}, pooled" in out
    assert f"wrote {dst}" in out
    # the reported displacement is that of the written points
    moved = np.linalg.norm(smoothed - read_point_cloud(src), axis=1)
    assert f"mean displacement {moved.mean():.4g}" in out
    err = lambda p: np.abs(p[:, 2] - 0.3 * np.sin(2 * p[:, 0])).mean()  # noqa: E731
    assert err(smoothed) < err(noisy)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_smooth_huge_coordinates_report_their_displacement(tmp_path, capsys):
    # at 1e200 the squared displacements overflow: the summary must not warn or say inf
    _, noisy = _noisy_height_field(200, seed=3)
    src, dst = tmp_path / "in.xyz", tmp_path / "out.xyz"
    write_point_cloud(src, noisy * 1e200)
    assert main(["smooth", str(src), str(dst), "--neighbors", "15", "-q"]) == 0
    out = capsys.readouterr().out
    moved = np.hypot.reduce(read_point_cloud(dst) - read_point_cloud(src), axis=1)
    assert np.isfinite(moved).all() and moved.max() > 0
    assert f"mean displacement {moved.mean():.4g} (max {moved.max():.4g})" in out


def test_smooth_options_and_normals(tmp_path, capsys):
    _, noisy = _noisy_height_field(200, seed=1)
    src, dst = tmp_path / "in.txt", tmp_path / "out.xyz"
    write_point_cloud(src, noisy)
    argv = [
        "smooth",
        str(src),
        str(dst),
        "--neighbors",
        "15",
        "--selection",
        "local",
        "--criterion",
        "loo",
        "--iterations",
        "1",
        "--degree",
        "1",
        "--normals",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "local loo selection: degree 1, rho median" in out
    assert "1 pass(es)" in out
    table = np.loadtxt(dst)
    assert table.shape == (200, 6)
    np.testing.assert_allclose(np.linalg.norm(table[:, 3:], axis=1), 1.0, atol=1e-7)
    # a height field z ~ f(x, y): normals close to +-z, consistently oriented
    assert np.all(table[:, 5] > 0.5) or np.all(table[:, 5] < -0.5)


def test_smooth_refine_planes_is_the_smoothers_option(tmp_path, capsys):
    from skrbf.surface import LocalTPSSmoother

    _, noisy = _noisy_height_field(200, seed=2)
    src = tmp_path / "in.xyz"
    write_point_cloud(src, noisy)
    common = ["--neighbors", "15", "--iterations", "2", "--seed", "3"]
    for refine in ("fit", "planes", "plane", "auto"):
        dst = tmp_path / f"{refine}.xyz"
        assert main(["smooth", str(src), str(dst), *common, "--refine", refine]) == 0
        smoother = LocalTPSSmoother(n_neighbors=15, n_passes=2, refine=refine, random_state=3)
        expected = smoother.fit_transform(read_point_cloud(src))
        np.testing.assert_allclose(read_point_cloud(dst), expected, rtol=0, atol=1e-12)
    # the first pass differs, so the outputs do
    planes = read_point_cloud(tmp_path / "planes.xyz")
    assert not np.allclose(read_point_cloud(tmp_path / "fit.xyz"), planes, atol=1e-9)
    # no --refine is the smoother's default
    assert main(["smooth", str(src), str(tmp_path / "d.xyz"), *common]) == 0
    np.testing.assert_array_equal(read_point_cloud(tmp_path / "d.xyz"), expected)
    assert main(["smooth", str(src), str(tmp_path / "x.xyz"), "--refine", "pca"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "skrbf: error: argument --refine: must be a str among" in err
    assert "Got 'pca'" in err or "got 'pca'" in err


def test_smooth_refine_offers_every_mode_of_the_smoother(tmp_path, capsys):
    from skrbf.surface import LocalTPSSmoother

    _, noisy = _noisy_height_field(120, seed=4)
    src = tmp_path / "in.xyz"
    write_point_cloud(src, noisy)
    modes = LocalTPSSmoother._parameter_constraints["refine"][0].options
    assert {"auto", "fit", "planes"} <= modes
    for mode in sorted(modes):
        dst = tmp_path / f"{mode}.xyz"
        args = ["smooth", str(src), str(dst), "--neighbors", "12", "--iterations", "2"]
        assert main([*args, "--refine", mode, "-q"]) == 0, mode
        assert read_point_cloud(dst).shape == (120, 3)


def test_smooth_blend_is_the_smoothers_option(tmp_path, capsys):
    from skrbf.surface import LocalTPSSmoother

    _, noisy = _noisy_height_field(200, seed=5)
    src = tmp_path / "in.xyz"
    write_point_cloud(src, noisy)
    common = ["--neighbors", "20", "--iterations", "1", "--seed", "1", "-q"]
    outputs = {}
    constraints = LocalTPSSmoother._parameter_constraints["blend"]
    modes = set().union(*(c.options for c in constraints if hasattr(c, "options")))
    assert "auto" in modes  # every string mode of the smoother is offered as it is
    for word, blend in (("yes", True), ("no", False), *((m, m) for m in sorted(modes))):
        dst = tmp_path / f"{word}.xyz"
        assert main(["smooth", str(src), str(dst), *common, "--blend", word]) == 0
        smoother = LocalTPSSmoother(n_neighbors=20, n_passes=1, blend=blend, random_state=1)
        expected = smoother.fit_transform(read_point_cloud(src))
        outputs[word] = read_point_cloud(dst)
        np.testing.assert_allclose(outputs[word], expected, rtol=0, atol=1e-12)
    # blending smooths differently from projecting each point on its own fit
    assert not np.allclose(outputs["yes"], outputs["no"], atol=1e-9)
    # no --blend is the smoother's default
    assert main(["smooth", str(src), str(tmp_path / "d.xyz"), *common]) == 0
    default = LocalTPSSmoother(n_neighbors=20, n_passes=1, random_state=1)
    np.testing.assert_allclose(
        read_point_cloud(tmp_path / "d.xyz"),
        default.fit_transform(read_point_cloud(src)),
        rtol=0,
        atol=1e-12,
    )


def test_smooth_blend_refusals_name_the_options(tmp_path, capsys):
    _, noisy = _noisy_height_field(120, seed=6)
    src, dst = tmp_path / "in.xyz", tmp_path / "out.xyz"
    write_point_cloud(src, noisy)
    args = ["smooth", str(src), str(dst), "--neighbors", "15", "-q"]
    capsys.readouterr()
    assert main([*args, "--blend", "yes", "--selection", "local"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("skrbf: error: cannot smooth")
    assert "--blend yes" in err and "--selection pooled" in err and "got --selection local" in err
    assert "blend=" not in err and "selection=" not in err
    assert not dst.exists()
    for bad in ("maybe", "True", "1"):
        assert main([*args, "--blend", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "argument --blend: must be one of yes, no, auto" in err
        assert err.rstrip().endswith(f"got {bad!r}")


def test_smooth_bad_file(tmp_path, capsys):
    src = tmp_path / "in.obj"
    src.write_text("v 0 0 0\n")
    assert main(["smooth", str(src), str(tmp_path / "out.xyz")]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("skrbf: error: input: Unsupported point-cloud file") and err.count("\n") == 1
    )


# ------------------------------------------------ vertex properties and normals (issue 12)
def _ply_scan(path, n=200, seed=2, text=False):
    """A noisy height field as a PLY scan with colours, intensity and stale normals."""
    plyfile = pytest.importorskip("plyfile")
    _, noisy = _noisy_height_field(n, seed=seed)
    rng = np.random.default_rng(seed)
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4"), ("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
    fields += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("intensity", "f4")]
    fields += [("return_number", "i2")]
    v = np.empty(n, dtype=fields)
    for j, c in enumerate("xyz"):
        v[c] = noisy[:, j]
    v["nx"], v["ny"], v["nz"] = 1.0, 0.0, 0.0  # stale: not the surface's
    for c in ("red", "green", "blue"):
        v[c] = rng.integers(0, 256, n)
    v["intensity"] = rng.uniform(0, 1, n)
    v["return_number"] = rng.integers(-3, 4, n)
    face = np.array([([0, 1, 2],)], dtype=[("vertex_indices", "i4", (3,))])
    elements = [plyfile.PlyElement.describe(v, "vertex"), plyfile.PlyElement.describe(face, "face")]
    plyfile.PlyData(elements, text=text).write(str(path))
    return v


_CARRIED = ("red", "green", "blue", "intensity", "return_number")


@pytest.mark.parametrize("text", [False, True], ids=["binary", "ascii"])
def test_smooth_ply_carries_properties_and_writes_normals(tmp_path, capsys, text):
    plyfile = pytest.importorskip("plyfile")
    src, dst = tmp_path / "scan.ply", tmp_path / "out.ply"
    v = _ply_scan(src, text=text)
    assert main(["smooth", str(src), str(dst), "--neighbors", "15", "-q"]) == 0
    assert capsys.readouterr().err == ""
    data = plyfile.PlyData.read(str(dst))
    assert [e.name for e in data.elements] == ["vertex"]  # a point cloud: faces dropped
    names = [p.name for p in data["vertex"].properties]
    assert names == ["x", "y", "z", "nx", "ny", "nz", *_CARRIED]
    points, properties = read_point_cloud(dst, return_properties=True)
    assert points.shape == (200, 3)
    for c in _CARRIED:  # unchanged, row for row, same dtype
        assert properties[c].dtype == v[c].dtype
        np.testing.assert_array_equal(properties[c], v[c])
    normals = np.column_stack([properties[c] for c in ("nx", "ny", "nz")])
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-7)
    # the surface's normals replaced the stale (1, 0, 0): a height field, so close to +-z
    assert np.all(normals[:, 2] > 0.5) or np.all(normals[:, 2] < -0.5)


def test_smooth_ply_no_normals_keeps_the_input_ones(tmp_path, capsys):
    src, dst = tmp_path / "scan.ply", tmp_path / "out.ply"
    v = _ply_scan(src)
    assert main(["smooth", str(src), str(dst), "--neighbors", "15", "--no-normals"]) == 0
    points, properties = read_point_cloud(dst, return_properties=True)
    assert list(properties) == ["nx", "ny", "nz", *_CARRIED]  # the input's order
    for c in properties:
        assert properties[c].dtype == v[c].dtype
        np.testing.assert_array_equal(properties[c], v[c])
    moved = np.linalg.norm(points - np.column_stack([v["x"], v["y"], v["z"]]), axis=1)
    assert moved.max() > 0  # smoothed all the same


@pytest.mark.parametrize(("flag", "columns"), [([], 3), (["--normals"], 6)])
def test_smooth_ply_to_xyz_says_what_is_dropped(tmp_path, capsys, flag, columns):
    src, dst = tmp_path / "scan.ply", tmp_path / "out.xyz"
    _ply_scan(src)
    assert main(["smooth", str(src), str(dst), "--neighbors", "15", *flag]) == 0
    err = capsys.readouterr().err
    dropped = ", ".join(_CARRIED if flag else ("nx", "ny", "nz", *_CARRIED))
    assert err == (
        f"skrbf: note: {src}'s vertex properties ({dropped}) are not written to {dst}: a text "
        "point cloud has x y z (and nx ny nz) only; write a .ply to keep them\n"
    )
    assert np.loadtxt(dst).shape == (200, columns)


def test_smooth_xyz_to_ply_writes_normals_by_default(tmp_path, capsys):
    pytest.importorskip("plyfile")
    _, noisy = _noisy_height_field(150, seed=4)
    src, dst = tmp_path / "in.xyz", tmp_path / "out.ply"
    write_point_cloud(src, noisy)
    assert main(["smooth", str(src), str(dst), "--neighbors", "15"]) == 0
    assert list(read_point_cloud(dst, return_properties=True)[1]) == ["nx", "ny", "nz"]
    assert main(["smooth", str(src), str(dst), "--neighbors", "15", "--no-normals"]) == 0
    assert read_point_cloud(dst, return_properties=True)[1] == {}


# ------------------------------------------------ --remove-outliers (issue 12)
def _scan_with_outliers(path, n=300, n_out=6, seed=7):
    """A noisy height field with a few points far off it, as PLY with an id per row."""
    plyfile = pytest.importorskip("plyfile")
    _, noisy = _noisy_height_field(n, seed=seed)
    far = np.arange(0, n, n // n_out)[:n_out]
    noisy[far, 2] += 0.5  # 25 noise sds above the surface
    v = np.empty(n, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("id", "i4"), ("red", "u1")])
    v["x"], v["y"], v["z"] = noisy.T
    v["id"] = np.arange(n)
    v["red"] = np.arange(n) % 256
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(path))
    return noisy, far


def test_smooth_remove_outliers_drops_rows_consistently(tmp_path, capsys):
    from skrbf.surface import LocalTPSSmoother

    src, dst, kept_all = tmp_path / "scan.ply", tmp_path / "out.ply", tmp_path / "all.ply"
    noisy, far = _scan_with_outliers(src)
    argv = ["smooth", str(src), str(dst), "--neighbors", "20", "--remove-outliers"]
    assert main(argv) == 0
    summary = capsys.readouterr().out
    # the same smoothing from Python: its outlier_mask_ says which rows go
    reference = LocalTPSSmoother(n_neighbors=20, random_state=0)
    expected = reference.fit_transform(noisy)
    mask = reference.outlier_mask_
    assert mask[far].all()  # the far points are flagged ...
    assert mask.sum() < 0.1 * mask.size  # ... and not much else
    points, properties = read_point_cloud(dst, return_properties=True)
    np.testing.assert_array_equal(properties["id"], np.flatnonzero(~mask))
    np.testing.assert_array_equal(properties["red"], np.flatnonzero(~mask) % 256)
    np.testing.assert_allclose(points, expected[~mask], rtol=0, atol=1e-12)
    normals = np.column_stack([properties[c] for c in ("nx", "ny", "nz")])
    np.testing.assert_allclose(normals, reference.normals_[~mask], rtol=0, atol=1e-12)
    threshold = reference.outlier_threshold
    assert f"removed {mask.sum()} outlier(s) (outlier score above {threshold:g})" in summary
    assert "Smoothed 300 points" in summary
    # without the option every row is written
    assert main(["smooth", str(src), str(kept_all), "--neighbors", "20"]) == 0
    assert read_point_cloud(kept_all).shape == (300, 3)


def test_smooth_outlier_threshold(tmp_path, capsys):
    from skrbf.surface import LocalTPSSmoother

    src, dst = tmp_path / "scan.ply", tmp_path / "out.xyz"
    noisy, _ = _scan_with_outliers(src)
    argv = ["smooth", str(src), str(dst), "--neighbors", "20", "--remove-outliers"]
    assert main([*argv, "--outlier-threshold", "1e9"]) == 0  # nothing is that far
    assert np.loadtxt(dst).shape == (300, 3)
    assert "removed 0 outlier(s) (outlier score above 1e+09)" in capsys.readouterr().out
    assert main([*argv, "--outlier-threshold", "2"]) == 0
    reference = LocalTPSSmoother(n_neighbors=20, outlier_threshold=2.0, random_state=0)
    reference.fit(noisy)
    assert np.loadtxt(dst).shape == ((~reference.outlier_mask_).sum(), 3)


def _xyz_with_intensity(path, n=120, seed=5):
    _, noisy = _noisy_height_field(n, seed=seed)
    np.savetxt(path, np.column_stack([noisy, np.arange(n)]))  # x y z intensity
    return noisy


def test_smooth_xyz_extra_columns_are_named_not_silently_dropped(tmp_path, capsys):
    src, dst = tmp_path / "scan.xyz", tmp_path / "out.xyz"
    _xyz_with_intensity(src)
    assert main(["smooth", str(src), str(dst), "--neighbors", "15"]) == 0
    err = capsys.readouterr().err
    assert err == (
        f"skrbf: note: {src} has 4 columns (first data line); only the first three (x y z) "
        f"are read, the other 1 are not written to {dst}\n"
    )
    assert np.loadtxt(dst).shape == (120, 3)


@pytest.mark.parametrize("how", ["same path", "symlink"])
def test_smooth_xyz_in_place_refuses_to_lose_columns(tmp_path, capsys, how):
    src = tmp_path / "scan.xyz"
    _xyz_with_intensity(src)
    before = src.read_bytes()
    dst = src
    if how == "symlink":
        dst = tmp_path / "link.xyz"
        dst.symlink_to(src)
    assert main(["smooth", str(src), str(dst), "--neighbors", "15"]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"skrbf: error: {str(src)!r} has 4 columns and only x y z are written back: smoothing "
        "it in place would lose the other 1; write to another file\n"
    )
    assert src.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted({src.name, dst.name})


def test_smooth_xyz_of_three_columns_in_place_says_nothing(tmp_path, capsys):
    src = tmp_path / "scan.xyz"
    _, noisy = _noisy_height_field(120, seed=5)
    write_point_cloud(src, noisy)
    assert main(["smooth", str(src), str(src), "--neighbors", "15"]) == 0
    assert capsys.readouterr().err == ""
    assert np.loadtxt(src).shape == (120, 3)


def test_smooth_xyz_with_normals_in_place_replaces_them(tmp_path, capsys):
    # x y z nx ny nz, as skrbf writes it: with --normals the old normals are
    # replaced by the new ones (as a .ply input's nx, ny, nz are)
    src = tmp_path / "scan.xyz"
    _, noisy = _noisy_height_field(120, seed=5)
    assert (
        main(["smooth", str(_xyz(tmp_path, noisy)), str(src), "--neighbors", "15", "--normals"])
        == 0
    )
    capsys.readouterr()
    assert main(["smooth", str(src), str(src), "--neighbors", "15", "--normals"]) == 0
    assert capsys.readouterr().err == ""
    assert np.loadtxt(src).shape == (120, 6)
    # without --normals the three columns would be lost: refused
    assert main(["smooth", str(src), str(src), "--neighbors", "15"]) == 2
    assert "has 6 columns" in capsys.readouterr().err


def _xyz(folder, points):
    path = folder / "plain.xyz"
    write_point_cloud(path, points)
    return path


def _k_said(smoother, asked):
    """The summary's neighborhood size for a fitted smoother and the asked --neighbors."""
    said = f"{smoother.n_neighbors_}, blended" if smoother.blend_ else f"{smoother.n_neighbors_}"
    if smoother.n_neighbors_ != asked:
        said += f" (chosen; --neighbors {asked})"
    return said


@pytest.mark.parametrize("blend", ["no", "auto"])
def test_smooth_summary_gives_the_neighborhood_size_used(tmp_path, capsys, blend):
    from skrbf.surface import LocalTPSSmoother

    src, dst = tmp_path / "scan.xyz", tmp_path / "out.xyz"
    _, noisy = _noisy_height_field(150, seed=4)
    write_point_cloud(src, noisy)
    assert main(["smooth", str(src), str(dst), "--neighbors", "20", "--blend", blend]) == 0
    out = capsys.readouterr().out
    ref = LocalTPSSmoother(20, blend=blend == "auto" and "auto", random_state=0).fit(noisy)
    said = _k_said(ref, 20)
    assert f"Smoothed 150 points from {src} with k = {said}, pooled" in out
    if blend == "auto":  # this cloud's noise is low: the blended branch, fewer neighbors
        assert said == "12, blended (chosen; --neighbors 20)"
