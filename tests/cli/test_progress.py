"""Progress on stderr (a terminal only, not with -q) and --help for every option."""

import argparse
import io
import os
import subprocess
import sys

import numpy as np
import pytest

import skrbf
from skrbf.cli import _build_parser, main
from skrbf.cli._progress import Progress
from skrbf.surface import write_point_cloud

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(skrbf.__file__)))


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def cloud(tmp_path):
    rng = np.random.default_rng(0)
    uv = rng.uniform(-1, 1, size=(200, 2))
    P = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])]) + rng.normal(scale=0.02, size=(200, 3))
    write_point_cloud(tmp_path / "in.xyz", P)
    return tmp_path / "in.xyz"


def test_progress_line_on_a_terminal_only():
    term = FakeTerminal()
    with Progress(stream=term, interval=1e6) as progress:
        progress.update("stage one")
        progress.message("a result", io.StringIO())
        progress.update("stage two")
    text = term.getvalue()
    assert text.startswith("\r\x1b[Kskrbf: stage one (0 s)")
    assert "\r\x1b[Kskrbf: stage two" in text
    assert text.endswith("\r\x1b[K")  # the line is erased at the end
    pipe = io.StringIO()
    with Progress(stream=pipe) as progress:
        progress.update("stage one")
        progress.message("a warning")
    assert pipe.getvalue() == "a warning\n"  # messages yes, the progress line no
    with Progress(enabled=False, stream=FakeTerminal()) as progress:
        progress.update("stage")
        assert progress.stream.getvalue() == ""


def _smooth(cloud, *extra):
    return ["smooth", str(cloud), str(cloud.with_name("out.xyz")), "--neighbors", "15", *extra]


def test_smooth_shows_stages_on_a_terminal(cloud, capsys, monkeypatch):
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert main(_smooth(cloud, "--iterations", "1")) == 0
    shown = term.getvalue()
    for stage in ("reading", "smoothing 200 points (k = 15, pooled loo)", "writing"):
        assert f"skrbf: {stage}" in shown
    # the smoother's pass messages show in the progress line, not as lines of their own
    assert "skrbf: smoothing 200 points (k = 15, pooled loo): pass 1: degree" in shown
    assert "[LocalTPSSmoother]" not in shown
    assert "Smoothed 200 points" in capsys.readouterr().out  # results stay on stdout


def test_quiet_and_pipes_show_no_progress(cloud, capsys, monkeypatch):
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert main(_smooth(cloud, "--iterations", "1", "-q")) == 0
    assert term.getvalue() == ""
    monkeypatch.undo()
    assert main(_smooth(cloud, "--iterations", "1")) == 0  # stderr is not a terminal
    assert capsys.readouterr().err == ""


def test_verbose_messages_go_to_stderr(cloud, capsys):
    assert main(_smooth(cloud, "--iterations", "1", "-v")) == 0
    out, err = capsys.readouterr()
    assert "[LocalTPSSmoother] pass 1" in err
    assert "LocalTPSSmoother" not in out and out.startswith("Smoothed 200 points")


def test_paper_shows_stages_on_a_terminal(tmp_path, capsys, monkeypatch):
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # tables only
    argv = ["paper", str(tmp_path), "--points", "20", "--neighbors", "8", "--bootstraps", "2"]
    assert main([*argv, "--noise", "0,1", "--neighbor-pool", "sample"]) == 0
    shown = term.getvalue()
    assert "skrbf: paper model-sample (1/1): noise 0.0 (1/2): neighborhoods" in shown
    assert "skrbf: paper model-sample (1/1): noise 1.0 (2/2): 20 x 2 bootstrap fits" in shown
    assert "wrote 5 files" in capsys.readouterr().out


@pytest.mark.skipif(sys.platform != "linux", reason="a pseudo-terminal")
def test_progress_on_a_real_terminal(cloud):
    import pty

    leader, follower = pty.openpty()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "skrbf", *_smooth(cloud, "--iterations", "1")],
            stdout=subprocess.PIPE,
            stderr=follower,
            env=dict(os.environ, PYTHONPATH=ROOT),
            text=True,
        )
        os.close(follower)
        follower = None
        chunks = []
        while True:
            try:
                data = os.read(leader, 4096)
            except OSError:  # EIO: the terminal's last writer has gone
                break
            if not data:
                break
            chunks.append(data)
        out, _ = proc.communicate(timeout=300)
    finally:
        os.close(leader)
        if follower is not None:
            os.close(follower)
    assert proc.returncode == 0
    shown = b"".join(chunks).decode()
    assert "skrbf: smoothing 200 points (k = 15, pooled loo)" in shown
    assert out.startswith("Smoothed 200 points")


def _subcommands():
    parser = _build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, action.choices


def test_every_option_has_help():
    _, commands = _subcommands()
    assert sorted(commands) == ["demo", "paper", "smooth"]
    for name, sub in commands.items():
        for action in sub._actions:
            assert action.help and action.help.strip(), (name, action.dest)
            assert "neighbour" not in action.help.lower()  # American spelling
        text = sub.format_help()
        assert "-q, --quiet" in text
    assert "--neighbor-pool {sample,all,both}" in commands["paper"].format_help()
    assert "--neighbours" not in commands["paper"].format_help()
    for option in ("--points N", "--neighbors K", "--bootstraps B", "--seed SEED"):
        lines = commands["paper"].format_help().splitlines()
        line = next(ln for ln in lines if ln.lstrip().startswith(option))
        assert len(line.split(option, 1)[1].strip()) > 10  # its help text follows


def test_help_exits_zero(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["paper", "--help"])
    assert exc.value.code == 0
    assert "--bootstraps B" in capsys.readouterr().out


def test_smooth_help_names_the_smoothers_defaults():
    # the help states the smoother's defaults in words: they must be its own
    from skrbf.surface import LocalTPSSmoother
    from skrbf.surface._local import MIN_NEIGHBORS

    _, commands = _subcommands()
    blend = next(a for a in commands["smooth"]._actions if a.dest == "blend")
    assert blend.default is None  # not passed on: the smoother's own default applies
    assert f"(default: the smoother's default, {LocalTPSSmoother().blend})" in blend.help
    neighbors = next(a for a in commands["smooth"]._actions if a.dest == "neighbors")
    assert f"at least {MIN_NEIGHBORS} " in neighbors.help
