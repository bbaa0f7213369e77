"""Every user error of the command line: one line ``skrbf: error: ...``, exit 2.

Checked before anything is computed (issue 10, items 8-10): the smoothing and
the study are replaced by functions that fail the test if they are reached.
A subset runs as real subprocesses (``python -m skrbf``), including writing
over the input under a file size limit (item 1).
"""

import os
import resource
import signal
import subprocess
import sys

import numpy as np
import pytest

import skrbf
import skrbf.cli._paper as paper_module
from skrbf.cli import main
from skrbf.surface import LocalTPSSmoother, write_point_cloud

try:
    import plyfile
except ImportError:
    plyfile = None

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(skrbf.__file__)))
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def cli_env(*prepend):
    """Environment for ``python -m skrbf`` that imports this checkout."""
    return dict(os.environ, PYTHONPATH=os.pathsep.join([*map(str, prepend), ROOT]))


@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(0)
    uv = rng.uniform(-1, 1, size=(300, 2))
    cloud = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    cloud += rng.normal(scale=0.02, size=cloud.shape)
    write_point_cloud(tmp_path / "good.xyz", cloud)
    write_point_cloud(tmp_path / "tiny.xyz", cloud[:10])
    (tmp_path / "empty.xyz").write_text("")
    (tmp_path / "comments.xyz").write_text("# x y z\n\n")
    (tmp_path / "bad.xyz").write_text("1 2 3\n4 5 x\n")
    (tmp_path / "nan.xyz").write_text("1 2 3\n4 nan 6\n")
    (tmp_path / "flat.xyz").write_text("1 2\n3 4\n")
    (tmp_path / "binary.xyz").write_bytes(bytes(range(128, 256)) * 8)
    (tmp_path / "folder.xyz").mkdir()
    (tmp_path / "mesh.obj").write_text("v 0 0 0\n")
    (tmp_path / "garbage.ply").write_bytes(b"\x00\xffnot a ply" * 30)
    (tmp_path / "afile").write_text("not a folder\n")
    return tmp_path


# (argv with {d} for the folder, part of the message)
SMOOTH_ERRORS = [
    (["smooth", "{d}/missing.xyz", "{d}/out.xyz"], "input '{d}/missing.xyz' does not exist"),
    (["smooth", "{d}/empty.xyz", "{d}/out.xyz"], "'{d}/empty.xyz' contains no points"),
    (["smooth", "{d}/comments.xyz", "{d}/out.xyz"], "contains no points"),
    (["smooth", "{d}/bad.xyz", "{d}/out.xyz"], "'{d}/bad.xyz', line 2: z is 'x', not a number"),
    (["smooth", "{d}/nan.xyz", "{d}/out.xyz"], "line 2: y is 'nan'; points must be finite"),
    (["smooth", "{d}/flat.xyz", "{d}/out.xyz"], "line 1: needs at least three numbers"),
    (["smooth", "{d}/binary.xyz", "{d}/out.xyz"], "is not a text point cloud"),
    (["smooth", "{d}/folder.xyz", "{d}/out.xyz"], "cannot read '{d}/folder.xyz': Is a directory"),
    (["smooth", "{d}/mesh.obj", "{d}/out.xyz"], "input: Unsupported point-cloud file"),
    (["smooth", "{d}/good.xyz", "{d}/out.obj"], "output: Unsupported point-cloud file"),
    (["smooth", "{d}/good.xyz", "{d}/no/such/out.xyz"], "output folder '{d}/no/such' does not"),
    (["smooth", "{d}/good.xyz", "{d}/afile/out.xyz"], "output folder '{d}/afile' is not a folder"),
    (["smooth", "{d}/good.xyz", "{d}/folder.xyz"], "output '{d}/folder.xyz' is a folder"),
    (["smooth", "{d}/good.xyz", "{d}/o.xyz", "--neighbors", "2"], "--neighbors: must be an int"),
    (["smooth", "{d}/good.xyz", "{d}/o.xyz", "--neighbors", "abc"], "invalid int value: 'abc'"),
    (["smooth", "{d}/tiny.xyz", "{d}/o.xyz", "--neighbors", "15"], "'{d}/tiny.xyz' has 10"),
    (["smooth", "{d}/good.xyz", "{d}/o.xyz", "--bootstraps", "0"], "--bootstraps: must be an int"),
    (["smooth", "{d}/good.xyz", "{d}/o.xyz", "--iterations", "0"], "argument --iterations: must"),
    (["smooth", "{d}/good.xyz", "{d}/o.xyz", "--iterations", "two"], "an integer or 'auto'"),
    (["smooth", "{d}/good.xyz", "{d}/o.xyz", "--seed", "-1"], "--seed: must be an integer from 0"),
    (["smooth", "{d}/good.xyz", "{d}/o.xyz", "--criterion", "aic"], "invalid choice: 'aic'"),
    (["smooth", "{d}/good.xyz"], "the following arguments are required: OUTPUT"),
    (
        ["smooth", "{d}/good.xyz", "{d}/o.xyz", "--outlier-threshold", "3"],
        "argument --outlier-threshold: only used with --remove-outliers",
    ),
    (
        ["smooth", "{d}/good.xyz", "{d}/o.xyz", "--remove-outliers", "--outlier-threshold", "x"],
        "argument --outlier-threshold: invalid float value: 'x'",
    ),
    (
        ["smooth", "{d}/good.xyz", "{d}/o.xyz", "--remove-outliers", "--outlier-threshold=-1"],
        "argument --outlier-threshold: must be",
    ),
]
PAPER_ERRORS = [
    (["paper", "{d}/p", "--points", "0"], "--points=0 must be at least 2"),
    (["paper", "{d}/p", "--points", "1"], "--points=1 must be at least 2"),
    (["paper", "{d}/p", "--points", "-5"], "--points=-5 must be at least 2"),
    (["paper", "{d}/p", "--points", "100000"], "exceeds the 35947 vertices of the bunny"),
    (
        ["paper", "{d}/p", "--points", "10", "--neighbors", "15", "--neighbor-pool", "sample"],
        "--neighbors=15 needs at least 15 points to take the neighbors from; --points is 10",
    ),
    (["paper", "{d}/p", "--points", "10", "--neighbors", "15"], "--points is 10"),  # both pools
    (["paper", "{d}/p", "--neighbors", "3"], "--neighbors=3 must be at least 4"),
    (["paper", "{d}/p", "--neighbors", "0"], "--neighbors=0 must be at least 4"),
    (["paper", "{d}/p", "--bootstraps", "0"], "--bootstraps=0 must be at least 1"),
    (["paper", "{d}/p", "--bootstraps", "-3"], "--bootstraps=-3 must be at least 1"),
    (["paper", "{d}/p", "--noise", "0,abc"], "'abc' is not a number"),
    (["paper", "{d}/p", "--noise", ""], "'' is not a number"),
    (["paper", "{d}/p", "--noise=-1"], "--noise=-1 must be finite and >= 0"),
    (["paper", "{d}/p", "--noise", "0,inf"], "--noise=0,inf must be finite and >= 0"),
    (
        ["paper", "{d}/p", "--noise", "0,1e400"],
        "argument --noise: '1e400' is too large for a float (it would be read as infinity)",
    ),
    (["paper", "{d}/p", "--noise", "0,0.0"], "--noise=0,0 must be distinct"),
    (["paper", "{d}/p", "--noise", "1e300"], "--noise=1e+300 must be at most 1e+150"),
    (["paper", "{d}/p", "--seed", "-1"], "--seed: must be an integer from 0 to 4294967295"),
    (["paper", "{d}/p", "--seed", "4294967295"], "--seed=4294967295 must be below"),
    (["paper", "{d}/p", "--frame", "world"], "invalid choice: 'world'"),
    (["paper", "{d}/afile/p"], "cannot create output folder '{d}/afile/p': '{d}/afile' is not"),
    (["paper", "{d}/afile"], "output folder '{d}/afile' exists and is not a folder"),
    (["paper", "{d}/p", "--neighbours", "all"], "the neighbor pool option is --neighbor-pool"),
    (["paper", "{d}/p", "--points", "1.5"], "invalid int value: '1.5'"),
]
OTHER_ERRORS = [
    (["demo", "--n-samples", "2"], "needs at least 3 distinct points"),
    (["demo", "--n-samples", "0"], "--n-samples: must be at least 1"),
    (["demo", "--noise", "nan"], "--noise: must be finite and >= 0"),
    (["demo", "--seed", "x"], "--seed: must be an integer"),
    (["fly"], "invalid choice: 'fly'"),
    ([], "the following arguments are required: COMMAND"),
]
ALL_ERRORS = SMOOTH_ERRORS + PAPER_ERRORS + OTHER_ERRORS


def _fill(argv, message, d):
    return [a.replace("{d}", str(d)) for a in argv], message.replace("{d}", str(d))


def _check_one_line(err, message):
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert err.startswith("skrbf: error: "), err
    assert "Traceback" not in err
    assert message in err


def _case_id(value):
    return " ".join(value)[:60] if isinstance(value, list) else ""


@pytest.fixture
def no_computing(monkeypatch):
    """Fail the test if the smoothing or the study starts."""

    def forbidden(*args, **kwargs):
        raise AssertionError("computing started before the input was validated")

    monkeypatch.setattr(LocalTPSSmoother, "fit", forbidden)
    monkeypatch.setattr(paper_module, "run_study", forbidden)


@pytest.mark.parametrize(("argv", "message"), ALL_ERRORS, ids=_case_id)
def test_user_error_is_one_line_before_computing(files, capsys, no_computing, argv, message):
    argv, message = _fill(argv, message, files)
    before = sorted(p.name for p in files.iterdir())
    assert main(argv) == 2
    _check_one_line(capsys.readouterr().err, message)
    assert sorted(p.name for p in files.iterdir()) == before  # nothing written or created


def test_paper_memory_budget(files, capsys, monkeypatch, no_computing):
    # a study whose dense matrices exceed skrbf's memory budget stops before
    # allocating them (not a MemoryError from deep inside numpy)
    monkeypatch.setenv("SKRBF_MEMORY_LIMIT", "1M")
    assert main(["paper", f"{files}/p"]) == 2
    _check_one_line(
        capsys.readouterr().err,
        "the study's 200 neighborhoods of 50 points needs 11.4 MiB of memory, more than the "
        "budget of 1.0 MiB (SKRBF_MEMORY_LIMIT); use fewer --points or --neighbors.",
    )
    monkeypatch.setenv("SKRBF_MEMORY_LIMIT", "lots")
    assert main(["paper", f"{files}/p"]) == 2
    _check_one_line(capsys.readouterr().err, "SKRBF_MEMORY_LIMIT='lots' is not a memory size")


def test_error_found_by_the_smoother_is_one_line(files, capsys):
    # degree=2 with k < 10 is the smoother's own rule (checked as its fit starts)
    argv = ["smooth", f"{files}/good.xyz", f"{files}/o.xyz", "--degree", "2", "--neighbors", "5"]
    assert main(argv) == 2
    # ... reported with the options' names
    _check_one_line(capsys.readouterr().err, "--degree 2 needs --neighbors >= 10")
    assert not (files / "o.xyz").exists()


@pytest.mark.skipif(IS_ROOT, reason="root may read and write anything")
def test_unreadable_input_and_unwritable_folder(files, capsys, no_computing):
    (files / "secret.xyz").write_text("1 2 3\n")
    (files / "secret.xyz").chmod(0)
    locked = files / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert main(["smooth", f"{files}/secret.xyz", f"{files}/o.xyz"]) == 2
        _check_one_line(capsys.readouterr().err, "Permission denied")
        assert main(["smooth", f"{files}/good.xyz", f"{locked}/o.xyz"]) == 2
        _check_one_line(capsys.readouterr().err, f"cannot write in '{locked}'")
        assert main(["paper", f"{locked}/study"]) == 2
        _check_one_line(capsys.readouterr().err, f"cannot write in '{locked}'")
    finally:
        locked.chmod(0o700)


@pytest.mark.skipif(sys.platform != "linux", reason="/proc is Linux's read-only file system")
def test_output_on_a_read_only_file_system(files, capsys, no_computing):
    # works for root too: nothing can be created in /proc
    assert main(["smooth", f"{files}/good.xyz", "/proc/skrbf-out.xyz"]) == 2
    _check_one_line(capsys.readouterr().err, "cannot write in '/proc'")
    assert main(["paper", "/proc/skrbf-study"]) == 2
    _check_one_line(capsys.readouterr().err, "cannot write in '/proc'")


@pytest.mark.parametrize("where", ["input", "output"])
def test_ply_without_plyfile(files, capsys, monkeypatch, no_computing, where):
    monkeypatch.setitem(sys.modules, "plyfile", None)  # import plyfile now fails
    (files / "cloud.ply").write_bytes(b"ply\n")
    src, dst = ("cloud.ply", "o.xyz") if where == "input" else ("good.xyz", "o.ply")
    assert main(["smooth", f"{files}/{src}", f"{files}/{dst}"]) == 2
    _check_one_line(capsys.readouterr().err, "needs the optional 'plyfile' package")


@pytest.mark.skipif(plyfile is None, reason="needs the optional plyfile")
def test_malformed_ply(files, capsys, no_computing):
    assert main(["smooth", f"{files}/garbage.ply", f"{files}/o.xyz"]) == 2
    _check_one_line(capsys.readouterr().err, "is not a readable PLY file")


@pytest.mark.skipif(plyfile is None, reason="needs the optional plyfile")
def test_vertex_list_property_is_one_line(files, capsys, no_computing):
    # the smoother would run, but the list could not be carried through: refused up front
    vertex = np.empty(20, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("tags", "O")])
    for c in "xyz":
        vertex[c] = np.arange(20.0)
    vertex["tags"] = [np.array([1, 2], "i4")] * 20
    path = files / "lists.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")]).write(str(path))
    assert main(["smooth", str(path), f"{files}/o.ply", "--neighbors", "5"]) == 2
    _check_one_line(
        capsys.readouterr().err, f"input: '{path}': the vertex property 'tags' is a list property"
    )


def test_every_point_an_outlier_is_one_line(files, capsys, monkeypatch):
    original = LocalTPSSmoother.fit_transform

    def all_outliers(self, points, y=None):
        out = original(self, points)
        self.outlier_mask_ = np.ones(out.shape[0], dtype=bool)
        return out

    monkeypatch.setattr(LocalTPSSmoother, "fit_transform", all_outliers)
    argv = ["smooth", f"{files}/good.xyz", f"{files}/o.xyz", "--neighbors", "15"]
    assert main([*argv, "--remove-outliers"]) == 2
    _check_one_line(capsys.readouterr().err, "--remove-outliers: every point of")
    assert not (files / "o.xyz").exists()


def test_write_failure_after_smoothing_keeps_the_input(files, capsys, monkeypatch):
    import skrbf.surface._io as io_module

    def fail(f, table):
        f.write("1.0 2.0 ")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io_module, "_write_xyz", fail)
    src = files / "good.xyz"
    before = src.read_bytes()
    argv = ["smooth", str(src), str(src), "--neighbors", "15", "--iterations", "1"]
    assert main(argv) == 2
    _check_one_line(capsys.readouterr().err, "No space left on device; ")
    assert src.read_bytes() == before
    assert not [p for p in files.iterdir() if p.name.startswith(".")]


def test_smooth_in_place(files, capsys):
    src = files / "good.xyz"
    noisy = np.loadtxt(src)
    assert main(["smooth", str(src), str(src), "--neighbors", "15", "--iterations", "1"]) == 0
    smoothed = np.loadtxt(src)
    assert smoothed.shape == noisy.shape and not np.array_equal(smoothed, noisy)
    assert f"wrote {src}" in capsys.readouterr().out


def test_paper_write_failure_is_one_line(files, capsys, monkeypatch):
    real = paper_module.atomic_write

    def fail_on_tables(path, *args, **kwargs):
        if path.name == "tables.md":
            raise OSError(28, "No space left on device")
        return real(path, *args, **kwargs)

    monkeypatch.setattr(paper_module, "atomic_write", fail_on_tables)
    argv = ["paper", f"{files}/p", "--points", "12", "--neighbors", "8", "--bootstraps", "2"]
    argv += ["--noise", "0", "--neighbor-pool", "sample"]
    assert main(argv) == 2
    _check_one_line(capsys.readouterr().err, "No space left on device")


def test_paper_small_neighborhoods_run(files, capsys, monkeypatch):
    # k = 4 (the minimum): bootstrap sets with fewer than 3 distinct sites are
    # drawn again instead of failing (before: ValueError from the engine)
    argv = ["paper", f"{files}/p", "--points", "30", "--neighbors", "4", "--bootstraps", "20"]
    argv += ["--noise", "0,1", "--neighbor-pool", "sample", "--seed", "3"]
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # tables only: faster
    assert main(argv) == 0
    csv = np.loadtxt(
        files / "p" / "model-sample" / "errors_noise1.0_paper.csv", delimiter=",", skiprows=1
    )
    assert csv.shape == (14, 3) and np.all(np.isfinite(csv)) and np.all(csv[:, 1:] >= 0)


# ------------------------------------------------------------ real subprocesses
SUBPROCESS_CASES = [
    # Every message is checked in process above (SMOOTH_ERRORS, PAPER_ERRORS); these two
    # check what only a real interpreter shows: the exit status and stderr of ``python -m
    # skrbf`` for an error in reading the data, and an optional package that fails to import
    # at start-up. Each costs an interpreter start with scikit-learn (3-4 CPU s).
    (["smooth", "{d}/bad.xyz", "{d}/out.xyz"], "line 2: z is 'x', not a number"),
    (["smooth", "{d}/good.ply", "{d}/o.xyz"], "needs the optional 'plyfile' package"),
]


def test_subprocess_user_errors(files):
    # launched together: each pays the interpreter's start-up, not the tests' patience
    fake = files / "fake-site"
    (fake / "plyfile").mkdir(parents=True)
    (fake / "plyfile" / "__init__.py").write_text("raise ImportError('plyfile is absent')\n")
    (files / "good.ply").write_bytes(b"ply\n")
    procs = []
    for argv, message in SUBPROCESS_CASES:
        argv, message = _fill(argv, message, files)
        env = cli_env(fake) if "plyfile" in message else cli_env()
        proc = subprocess.Popen(
            [sys.executable, "-m", "skrbf", *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        procs.append((proc, argv, message))
    for proc, argv, message in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 2, (argv, err)
        _check_one_line(err, message)
    assert not (files / "out.xyz").exists() and not (files / "o.xyz").exists()


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # (Python ignores it too) writes raise EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))  # as `ulimit -f 8`


@pytest.mark.skipif(sys.platform != "linux", reason="POSIX file size limit")
def test_smooth_in_place_under_a_file_size_limit(files):
    # issue 10, item 1: `ulimit -f 8; skrbf smooth a.xyz a.xyz` truncated a.xyz to 8,192 bytes
    src = files / "good.xyz"
    before = src.read_bytes()
    assert len(before) > 8192
    proc = subprocess.run(
        [sys.executable, "-m", "skrbf", "smooth", str(src), str(src), "--neighbors", "15"],
        capture_output=True,
        text=True,
        env=cli_env(),
        preexec_fn=_limit_file_size,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    _check_one_line(proc.stderr, f"cannot write '{src}': File too large; '{src}' is unchanged")
    assert src.read_bytes() == before
    assert not [p for p in files.iterdir() if p.name.startswith(".good.xyz")]


def test_study_value_error_is_one_line(files, capsys, monkeypatch):
    # a ValueError from the study's computation (here: the engine's check of a
    # bootstrap set) is the library's message for data it cannot use
    def engine(*args, **kwargs):
        raise ValueError("cv: split 0 trains on 2 distinct points, fewer than the 3 ...")

    monkeypatch.setattr(paper_module, "many_path_errors", engine)
    argv = ["paper", f"{files}/p", "--points", "12", "--neighbors", "8", "--bootstraps", "2"]
    assert main([*argv, "--noise", "0", "--neighbor-pool", "sample"]) == 2
    _check_one_line(
        capsys.readouterr().err,
        "skrbf: error: the study cannot run (model-sample): cv: split 0 trains on 2 distinct",
    )


def test_a_bug_still_shows_its_traceback(files, monkeypatch):
    # only user errors are turned into one line: anything else propagates
    def engine(*args, **kwargs):
        raise IndexError("a bug")

    monkeypatch.setattr(paper_module, "many_path_errors", engine)
    argv = ["paper", f"{files}/p", "--points", "12", "--neighbors", "8", "--bootstraps", "2"]
    with pytest.raises(IndexError, match="a bug"):
        main([*argv, "--noise", "0", "--neighbor-pool", "sample"])
