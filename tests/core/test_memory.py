"""skrbf._core._memory: the memory budget."""

import pytest

from skrbf._core import _memory
from skrbf._core._fit import dense_fit_bytes


@pytest.mark.parametrize(
    ("text", "expected"),
    [("1000", 1000), ("2K", 2048), ("1.5G", int(1.5 * 2**30)), ("3MiB", 3 * 2**20), ("none", None)],
)
def test_env_override(monkeypatch, text, expected):
    monkeypatch.setenv("SKRBF_MEMORY_LIMIT", text)
    assert _memory.memory_budget() == expected


def test_bad_env_value(monkeypatch):
    monkeypatch.setenv("SKRBF_MEMORY_LIMIT", "lots")
    with pytest.raises(ValueError, match="SKRBF_MEMORY_LIMIT"):
        _memory.memory_budget()


def test_default_is_a_fraction_of_available(monkeypatch):
    monkeypatch.delenv("SKRBF_MEMORY_LIMIT", raising=False)
    monkeypatch.setattr(_memory, "available_memory", lambda: 1000)
    assert _memory.memory_budget() == int(_memory.MEMORY_FRACTION * 1000)
    monkeypatch.setattr(_memory, "available_memory", lambda: None)
    assert _memory.memory_budget() is None
    _memory.check_memory(10**15, what="x", hint="y")  # unknown memory: no limit
    monkeypatch.setattr(_memory, "available_memory", lambda: 1000)
    _memory.check_memory(2**20, what="x", hint="y")  # small requests pass unchecked


def test_available_memory_is_positive():
    avail = _memory.available_memory()
    assert avail is None or avail > 0


def test_check_memory_message(monkeypatch):
    monkeypatch.delenv("SKRBF_MEMORY_LIMIT", raising=False)
    monkeypatch.setattr(_memory, "available_memory", lambda: 2**30)
    with pytest.raises(ValueError, match=r"fit needs 2\.0 GiB .* budget of 819\.2 MiB .*; do less"):
        _memory.check_memory(2 * 2**30, what="fit", hint="do less")


def test_dense_fit_bytes_is_quadratic():
    assert dense_fit_bytes(10_000) > 8 * 10_000**2
    assert dense_fit_bytes(20_000) / dense_fit_bytes(10_000) == pytest.approx(4, rel=1e-3)
