"""Typed reads from TOML documents: the one reader of scenario, suite, sensor and sweep files.

``read_toml(path, what)`` loads a file; ``TomlTable(file, path, table, keys)`` reads one table of it field by field,
checking types and ranges, and ``finish()`` rejects the keys nobody read. Every error is a ValueError worded
``FILE: FIELD: problem (got VALUE)``, for example ``s.toml: agents[0].count: must be >= 0, got -2``::

    t = TomlTable("s.toml", "", tomllib.loads(text), keys=("duration", "robot"))
    duration = t.number("duration", 40.0, lo=0.0, lo_open=True)
    robot = t.section("robot")
    start = robot.vector("start", 3, (0.0, 0.0, 0.0))
    robot.finish()
    t.finish()
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Collection
from pathlib import Path
from typing import TypeVar

from perception.core.numbers import is_finite_number

T = TypeVar("T")


class TomlTable:
    """One TOML table of ``file`` at dotted ``path`` (``""`` for the top level). ``keys``: the allowed keys, checked at
    once (a misspelt key is a clearer message than the missing one it hides); without them ``finish()`` checks."""

    def __init__(self, file: str, path: str, table: object, keys: tuple[str, ...] | None = None):
        self.file, self.path = file, path
        if not isinstance(table, dict):
            raise self.error("", f"expected a table, got {table!r}")
        self.table: dict = table
        self.read: set[str] = set()
        if keys is not None:
            unknown = sorted(set(table) - set(keys))
            if unknown:
                raise self.error(
                    unknown[0], f"unknown key (value {table[unknown[0]]!r}); known keys: {', '.join(keys)}"
                )

    # -- messages and bookkeeping --------------------------------------------------------------------------------------

    def error(self, key: str, problem: str) -> ValueError:
        """``FILE: PATH.KEY: problem``, ready to raise."""
        where = f"{self.path}.{key}" if self.path and key else (self.path or key or "<top level>")
        return ValueError(f"{self.file}: {where}: {problem}")

    def has(self, key: str) -> bool:
        return key in self.table

    def take(self, key: str) -> object:
        """The raw value of ``key`` (None when absent), marked as read: for fields another reader parses."""
        self.read.add(key)
        return self.table.get(key)

    def finish(self) -> None:
        """Raise on the first key (in sorted order) that no read asked for."""
        unknown = sorted(set(self.table) - self.read)
        if unknown:
            raise self.error(
                unknown[0],
                f"unknown key (value {self.table[unknown[0]]!r}); known keys: {', '.join(sorted(self.read))}",
            )

    # -- scalars -------------------------------------------------------------------------------------------------------

    def number(
        self,
        key: str,
        default: float | None = None,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> float:
        """A finite float in [lo, hi] (``lo_open``: > lo); ``default`` None makes the key required."""
        value = self.take(key)
        if value is None:
            if default is None:
                raise self.error(key, "missing (a number is required)")
            return float(default)
        if not is_finite_number(value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        value = float(value)
        if lo is not None and (value < lo or (lo_open and value == lo)):
            raise self.error(key, f"must be {'>' if lo_open else '>='} {lo}, got {value!r}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {value!r}")
        return value

    def integer(self, key: str, default: int | None = None, lo: int | None = None, hi: int | None = None) -> int:
        """An integer (not a bool, not 2.0) in [lo, hi]; ``default`` None makes the key required."""
        value = self.take(key)
        if value is None:
            if default is None:
                raise self.error(key, "missing (an integer is required)")
            return default
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {value!r}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo}, got {value!r}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {value!r}")
        return value

    def string(self, key: str, default: str | None = None) -> str:
        value = self.take(key)
        if value is None:
            if default is None:
                raise self.error(key, "missing (a string is required)")
            return default
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        return value

    def boolean(self, key: str, default: bool | None = None) -> bool:
        value = self.take(key)
        if value is None:
            if default is None:
                raise self.error(key, "missing (true or false is required)")
            return default
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def choice(self, key: str, default: str | None, options: Collection[str]) -> str:
        """One of ``options`` (a string); ``default`` None makes the key required."""
        value = self.take(key)
        if value is None:
            if default is None:
                raise self.error(key, f"missing (one of {', '.join(sorted(options))} is required)")
            value = default
        if not isinstance(value, str) or value not in options:
            raise self.error(key, f"{value!r} is not one of {', '.join(sorted(options))}")
        return value

    # -- lists ---------------------------------------------------------------------------------------------------------

    def vector(self, key: str, n: int, default: tuple[float, ...] | None = None, value=None) -> tuple[float, ...]:
        """``n`` finite numbers as floats. ``value``: check this item instead of the key's (an element of a list)."""
        if value is None:
            value = self.take(key)
        if value is None:
            if default is None:
                raise self.error(key, f"missing (a list of {n} numbers is required)")
            return tuple(float(v) for v in default)
        ok = isinstance(value, list | tuple) and len(value) == n
        if not ok or not all(is_finite_number(v) for v in value):
            raise self.error(key, f"expected {n} finite numbers, got {value!r}")
        return tuple(float(v) for v in value)

    def vectors(self, key: str, sizes: tuple[int, ...]) -> tuple[tuple[float, ...], ...]:
        """A list of points, each with one of the allowed ``sizes`` of numbers; () when absent."""
        value = self.take(key)
        if value is None:
            return ()
        if not isinstance(value, list):
            raise self.error(key, f"expected a list of points, got {value!r}")
        out = []
        for i, item in enumerate(value):
            n = len(item) if isinstance(item, list) and len(item) in sizes else sizes[0]
            out.append(self.vector(f"{key}[{i}]", n, value=item if isinstance(item, list) else [item]))
        return tuple(out)

    # -- nested tables -------------------------------------------------------------------------------------------------

    def _child_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def sub(self, key: str, keys: tuple[str, ...] | None = None) -> TomlTable | None:
        """The sub-table ``[path.key]``; None when absent."""
        value = self.take(key)
        if value is None:
            return None
        return TomlTable(self.file, self._child_path(key), value, keys)

    def section(self, key: str, keys: tuple[str, ...] | None = None) -> TomlTable:
        """The sub-table ``[path.key]``; an empty one when absent (every field then takes its default)."""
        value = self.take(key)
        return TomlTable(self.file, self._child_path(key), {} if value is None else value, keys)

    def subs(self, key: str, keys: tuple[str, ...] | None = None) -> list[TomlTable]:
        """The array of tables ``[[path.key]]``; [] when absent."""
        value = self.take(key)
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.error(key, f"expected an array of tables ([[{key}]]), got {value!r}")
        prefix = self._child_path(key)
        return [TomlTable(self.file, f"{prefix}[{i}]", v, keys) for i, v in enumerate(value)]

    def build(self, key: str, fn: Callable[..., T], *args, **kw) -> T:
        """``fn(*args, **kw)`` (a config constructor), its ValueError re-raised as an error of ``key``."""
        try:
            return fn(*args, **kw)
        except ValueError as exc:
            raise self.error(key, str(exc)) from None


def read_toml(path: Path, what: str) -> dict:
    """The TOML document of a ``what`` file (scenario, suite); a missing file or bad TOML names the file."""
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not a {what} file")
    if not path.is_file():
        raise FileNotFoundError(f"{what} file {path} not found")
    raw = path.read_bytes()
    if b"\x00" in raw:
        raise ValueError(f"{path}: a binary file, not a {what} TOML file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start})") from None
    try:
        return tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ValueError(f"{path}: not valid TOML: arrays or tables nested too deeply") from None
