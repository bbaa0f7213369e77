"""skrbf._files.atomic_write: the one way skrbf writes files."""

import os
import stat

import pytest

from skrbf._files import atomic_write


def test_replaces_only_on_success(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("old\n")
    with atomic_write(path) as f:
        f.write("new")
        assert path.read_text() == "old\n"  # nothing visible until the block ends
        assert len(list(tmp_path.iterdir())) == 2
    assert path.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


@pytest.mark.parametrize("error", [OSError(28, "No space left on device"), KeyboardInterrupt()])
def test_failure_leaves_target_and_no_temporary(tmp_path, error):
    path = tmp_path / "out.bin"
    path.write_bytes(b"original")
    with pytest.raises(type(error)):
        with atomic_write(path, "wb") as f:
            f.write(b"x" * 100_000)
            raise error
    assert path.read_bytes() == b"original"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


def test_new_file_failure_creates_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_write(tmp_path / "new.txt") as f:
            f.write("partial")
            raise RuntimeError
    assert not list(tmp_path.iterdir())


def test_missing_directory(tmp_path):
    with pytest.raises(FileNotFoundError):
        with atomic_write(tmp_path / "no" / "such.txt"):
            pass  # pragma: no cover
    assert not list(tmp_path.iterdir())


def test_target_is_a_directory(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(IsADirectoryError):
        with atomic_write(tmp_path / "d") as f:
            f.write("x")
    assert [p.name for p in tmp_path.iterdir()] == ["d"]


@pytest.mark.skipif(os.name != "posix", reason="POSIX modes and links")
def test_keeps_mode_and_follows_symlinks(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("a")
    real.chmod(0o640)
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    with atomic_write(link) as f:
        f.write("b")
    assert link.is_symlink() and real.read_text() == "b"
    assert stat.S_IMODE(real.stat().st_mode) == 0o640
    new = tmp_path / "new.txt"
    with atomic_write(new) as f:
        f.write("c")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(new.stat().st_mode) == 0o666 & ~umask  # as open() creates it


def test_text_mode_writes_utf8_and_newlines(tmp_path):
    path = tmp_path / "t.txt"
    with atomic_write(path) as f:
        f.write("rho ≥ 0\nend\n")
    assert path.read_bytes() == "rho ≥ 0\nend\n".encode()


def test_bad_mode(tmp_path):
    with pytest.raises(ValueError, match="mode must be"):
        with atomic_write(tmp_path / "x", "a"):
            pass  # pragma: no cover
