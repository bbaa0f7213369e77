"""The memory budget of skrbf's dense computations.

A dense fit on ``n`` points needs ``O(n^2)`` memory (the kernel matrix and
its factorisation). Before allocating it, an estimator calls
:func:`check_memory` with the bytes it needs; when they exceed the budget a
``ValueError`` says so and names the alternative, instead of a
``MemoryError`` (or the system swapping) from deep inside numpy.

The budget is, in this order of precedence:

1. the environment variable ``SKRBF_MEMORY_LIMIT``: a number of bytes, with
   an optional suffix ``K``, ``M``, ``G`` or ``T`` (powers of 1024; e.g.
   ``"8G"``), or ``"none"`` / ``"0"`` for no limit;
2. otherwise :data:`MEMORY_FRACTION` (0.8) of the memory available now
   (``MemAvailable`` of ``/proc/meminfo``, else ``os.sysconf``'s available
   physical pages);
3. when neither can be determined, no limit.

Without the environment variable, requests below :data:`ALWAYS_AFFORDABLE`
(64 MiB) pass unchecked.

The environment variable is read at every check, so it can be set after
import (``os.environ["SKRBF_MEMORY_LIMIT"] = "2G"``).
"""

import os
import re

__all__ = [
    "MEMORY_FRACTION",
    "available_memory",
    "check_memory",
    "format_bytes",
    "memory_budget",
]

#: Fraction of the currently available memory that one dense computation may use.
MEMORY_FRACTION = 0.8
#: Without ``SKRBF_MEMORY_LIMIT``, requests up to this many bytes are not checked.
ALWAYS_AFFORDABLE = 64 * 2**20

_ENV = "SKRBF_MEMORY_LIMIT"
_UNITS = {"": 1, "B": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def available_memory():
    """Bytes of memory available to a new allocation, or ``None`` if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def _parse_limit(text):
    if text.strip().lower() in ("none", "0", ""):
        return None
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)i?B?\s*", text, re.I)
    if m is None:
        raise ValueError(
            f"{_ENV}={text!r} is not a memory size; use bytes with an optional "
            "K/M/G/T suffix (e.g. '8G'), or 'none'."
        )
    return int(float(m.group(1)) * _UNITS[m.group(2).upper()])


def memory_budget():
    """The budget in bytes (``None`` means no limit); see the module docstring."""
    env = os.environ.get(_ENV)
    if env is not None:
        return _parse_limit(env)
    avail = available_memory()
    return None if avail is None else int(MEMORY_FRACTION * avail)


def format_bytes(n):
    """``n`` bytes as a short human-readable string (``'1.5 GiB'``)."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} B"


def check_memory(n_bytes, *, what, hint):
    """Raise ``ValueError`` when ``n_bytes`` exceed :func:`memory_budget`.

    Parameters
    ----------
    n_bytes : int
        Memory the computation is about to allocate.
    what : str
        What needs it, for the message (e.g. ``"the exact fit on 200000
        distinct points"``).
    hint : str
        What to do instead (e.g. ``"use n_basis=k (rank-reduced spline)"``).

    Examples
    --------
    >>> import os
    >>> from skrbf._core._memory import check_memory
    >>> os.environ["SKRBF_MEMORY_LIMIT"] = "1M"
    >>> try:
    ...     check_memory(2**30, what="A demo", hint="use less")
    ... except ValueError as exc:
    ...     print(exc)  # doctest: +NORMALIZE_WHITESPACE
    A demo needs 1.0 GiB of memory, more than the budget of 1.0 MiB (SKRBF_MEMORY_LIMIT); use
    less.
    >>> del os.environ["SKRBF_MEMORY_LIMIT"]
    """
    if n_bytes <= ALWAYS_AFFORDABLE and _ENV not in os.environ:
        return  # not worth reading /proc/meminfo for (fixed cost of small fits)
    budget = memory_budget()
    if budget is None or n_bytes <= budget:
        return
    source = (
        _ENV
        if _ENV in os.environ
        else f"{MEMORY_FRACTION:.0%} of the available memory; set {_ENV} to change it"
    )
    raise ValueError(
        f"{what} needs {format_bytes(n_bytes)} of memory, more than the budget of "
        f"{format_bytes(budget)} ({source}); {hint}."
    )
