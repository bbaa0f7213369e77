"""A one-line progress display on stderr for long command-line runs.

Shown only when stderr is a terminal and ``-q`` was not given: the line
``skrbf: <stage> (<elapsed> s)`` is redrawn in place (a carriage return and
an erase-line code) as the stage changes and, while a stage runs, once a
second with the elapsed time. Logs, pipes and files never receive it.
"""

import os
import sys
import threading
import time

__all__ = ["Progress"]


class Progress:
    """Progress line on ``stream`` (default: ``sys.stderr``).

    Parameters
    ----------
    enabled : bool or None, default=None
        ``None``: on when ``stream`` is a terminal.
    stream : file object, optional
        Where to draw (``sys.stderr`` at construction time by default).
    interval : float, default=1.0
        Seconds between redraws of a running stage.

    Use as a context manager; :meth:`update` names the current stage and
    :meth:`message` prints a line (to stderr or stdout) above the progress line.
    """

    def __init__(self, enabled=None, stream=None, interval=1.0):
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.interval = interval
        self._stage = None
        self._t0 = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None

    def __enter__(self):
        self._t0 = time.monotonic()
        if self.enabled:
            self._thread = threading.Thread(target=self._tick, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            self._clear()
        return False

    def _clear(self):
        if self.enabled and self._stage is not None:
            self.stream.write("\r\x1b[K")
            self.stream.flush()

    def _draw(self):
        if self.enabled and self._stage is not None:
            elapsed = time.monotonic() - self._t0
            self.stream.write(f"\r\x1b[Kskrbf: {self._stage} ({elapsed:.0f} s)")
            self.stream.flush()

    def _tick(self):
        while not self._stop.wait(self.interval):
            with self._lock:
                self._draw()

    def update(self, stage):
        """Show ``stage`` as the current step."""
        with self._lock:
            self._stage = stage
            self._draw()

    def message(self, text, stream=None):
        """Print ``text`` as a line of ``stream`` (default: the progress stream).

        The progress line is erased first and drawn again after, so output
        on the same terminal never runs into it.
        """
        out = self.stream if stream is None else stream
        with self._lock:
            self._clear()
            try:
                out.write(f"{text}\n")
                out.flush()
            except BrokenPipeError:  # e.g. `skrbf paper | head`: the files still get written
                _silence(out)
            self._draw()

    def writer(self, handle=None):
        """A file-like object whose lines go to ``handle`` (default: :meth:`message`)."""
        return _LineWriter(self.message if handle is None else handle)


def _silence(stream):
    """Send the rest of a closed pipe's output to os.devnull (no error at exit)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, stream.fileno())
    finally:
        os.close(devnull)


class _LineWriter:
    """Collects writes into lines, each passed to ``handle`` (for redirect_stdout)."""

    def __init__(self, handle):
        self._handle = handle
        self._buffer = ""

    def write(self, text):
        self._buffer += text
        *lines, self._buffer = self._buffer.split("\n")
        for line in lines:
            self._handle(line)
        return len(text)

    def flush(self):
        pass
