"""Typed reading of one TOML table against a key schema: known keys, their kinds, defaults
and ranges. Every error names the file, the section and the key (and, for a misspelt key,
the closest known one), before any work starts.

    values = read_table(raw["ocp"], OCP_KEYS, "tasks/perching.toml [ocp]")

Pure functions; the task loader (`codesign.task`) holds the schemas.
"""

from __future__ import annotations

import difflib
import math
import numbers
from dataclasses import dataclass
from typing import Any, Mapping

#: the kinds a key can have
KINDS = ("int", "number", "bool", "str", "vector", "numbers", "states")


class TableError(ValueError):
    """A TOML table has an unknown key, misses a required one, or has a value of the wrong kind."""


@dataclass(frozen=True)
class Key:
    """One key of a table: its kind ("int", "number", "bool", "str", "vector": `length`
    finite numbers, "numbers": a list of finite numbers of any length, each checked against
    `least` and `positive`, "states": a non-empty list of `length`-vectors), whether it must be present
    (`default` is used when it is not), an inclusive lower bound `least`, a `positive` flag
    (> 0) and, for a str, the allowed `choices`."""

    kind: str
    required: bool = True
    default: Any = None
    least: float | None = None
    positive: bool = False
    length: int = 0
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown key kind {self.kind!r}; known: {KINDS}")


def optional(kind: str, default: Any, **kw: Any) -> Key:
    """A key that may be left out, then taking `default`."""
    return Key(kind, required=False, default=default, **kw)


def closest(key: str, known: list[str] | tuple[str, ...] | set[str]) -> str | None:
    """The known key nearest to a misspelt `key` (difflib ratio >= 0.6), or None."""
    hits = difflib.get_close_matches(key, sorted(known), n=1, cutoff=0.6)
    return hits[0] if hits else None


def unknown_key_message(key: str, known: Mapping[str, Any] | list[str], where: str) -> str:
    """'<where>: unknown key 'k'; did you mean 'x'? (known keys: ...)'."""
    names = sorted(known)
    near = closest(key, names)
    hint = f"; did you mean '{near}'?" if near else ""
    return f"{where}: unknown key '{key}'{hint} (known keys: {', '.join(names)})"


def read_table(table: Any, schema: Mapping[str, Key], where: str) -> dict[str, Any]:
    """The values of `table` by `schema`: every key checked and converted (int, float, bool,
    str, tuple of floats, tuple of tuples), defaults filled in. Raises TableError naming
    `where` (file and section) and the key on an unknown key, a missing required key or a
    value of the wrong kind or range."""
    if not isinstance(table, Mapping):
        raise TableError(f"{where}: must be a table of keys, got {table!r}")
    for key in table:
        if key not in schema:
            raise TableError(unknown_key_message(key, schema, where))
    out = {}
    for key, spec in schema.items():
        if key not in table:
            if spec.required:
                raise TableError(f"{where}: missing key '{key}'")
            out[key] = spec.default
            continue
        out[key] = read_value(table[key], spec, f"{where}: '{key}'")
    return out


def read_value(value: Any, spec: Key, what: str) -> Any:
    """One value by its Key; `what` names it in the error ("<file> [section]: 'key'")."""
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise TableError(f"{what} must be true or false, got {value!r}")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise TableError(f"{what} must be a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise TableError(f"{what} must be one of {', '.join(map(repr, spec.choices))}, got {value!r}")
        return value
    if spec.kind == "vector":
        return _vector(value, spec.length, what)
    if spec.kind == "numbers":
        if not _is_sequence(value):
            raise TableError(f"{what} must be a list of numbers, got {value!r}")
        item = Key("number", least=spec.least, positive=spec.positive)
        return tuple(read_value(v, item, f"{what}[{i}]") for i, v in enumerate(value))
    if spec.kind == "states":
        if not _is_sequence(value) or not len(value):
            raise TableError(f"{what} must be a non-empty list of states ({spec.length} numbers each), got {value!r}")
        return tuple(_vector(v, spec.length, f"{what}[{i}]") for i, v in enumerate(value))
    number = _number(value, spec.kind == "int", what)
    if spec.least is not None and number < spec.least:
        raise TableError(f"{what} must be >= {spec.least:g}, got {value!r}")
    if spec.positive and not number > 0:
        raise TableError(f"{what} must be > 0, got {value!r}")
    return number


def _number(value: Any, integer: bool, what: str) -> int | float:
    """A finite int (integer) or float from a TOML value (or a numpy scalar, from code);
    bools and strings are refused, and so is a float where an integer is asked (16.7 is not
    truncated to 16)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        kind = "an integer" if integer else "a number"
        raise TableError(f"{what} must be {kind}, got {value!r}")
    if integer:
        if not isinstance(value, numbers.Integral):
            raise TableError(f"{what} must be an integer, got {value!r}")
        return int(value)
    if not math.isfinite(value):
        raise TableError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _is_sequence(value: Any) -> bool:
    """A list (TOML), tuple or array (code), not a string or a table."""
    return hasattr(value, "__len__") and hasattr(value, "__getitem__") and not isinstance(value, (str, bytes, Mapping))


def _vector(value: Any, length: int, what: str) -> tuple[float, ...]:
    """`length` finite numbers; the message names the first bad entry by its index."""
    if not _is_sequence(value) or len(value) != length:
        raise TableError(f"{what} must be a list of {length} numbers, got {value!r}")
    return tuple(float(_number(v, False, f"{what}[{i}]")) for i, v in enumerate(value))
