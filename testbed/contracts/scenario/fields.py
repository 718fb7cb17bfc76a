"""The checking machinery of the testbed's YAML files (scenarios, experiment files): a
``Field`` per key, value parsers, and every problem collected as one ``Problem`` line
(``path: expected ..., found ...``), never stopping at the first one.

A parser is ``(value, path, problems) -> parsed value``; on a bad value it appends a
``Problem`` and returns ``INVALID``. ``parse_mapping`` checks a mapping against a table of
``Field``s (unknown keys, missing required keys, each value).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

INVALID = object()  # returned by a parser when it recorded a problem
REQUIRED = object()  # the default of a key that must be given


@dataclass(frozen=True)
class Problem:
    """One problem of a file: ``path`` (dotted, ``a.b[2].c``) names the key, as a line ``path:
    expected ..., found ...``."""

    path: str
    expected: str
    found: str

    def __str__(self) -> str:
        return f"{self.path}: expected {self.expected}, found {self.found}"


class ScenarioError(ValueError):
    """The scenario has problems; ``problems`` lists them all."""

    def __init__(self, problems: list[Problem], source: str = "scenario"):
        self.problems = problems
        self.source = source
        super().__init__("\n".join(f"{source}: {p}" for p in problems))


def describe(value: Any) -> str:
    """How a found value reads in an error message."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):  # control characters escaped: a problem stays one line
        shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in value)
        return f"'{shown}' (text)" if len(shown) < 40 else f"'{shown[:37]}...' (text)"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


# ---------------------------------------------------------------------------------------------
# Value parsers: (value, path, problems) -> parsed value or INVALID.

Parser = Callable[[Any, str, list], Any]


def number(lo: float | None = None, lo_open: bool = False, hi: float | None = None, what: str = "a number") -> Parser:
    def parse(v, path, problems):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        if lo is not None and (v <= lo if lo_open else v < lo):
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        if hi is not None and v > hi:
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        return float(v)
    return parse


def integer(lo: int = 0, what: str = "a non-negative integer") -> Parser:
    def parse(v, path, problems):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        return int(v)
    return parse


def text(v, path, problems):
    if not isinstance(v, str) or not v.strip():
        problems.append(Problem(path, "non-empty text", describe(v)))
        return INVALID
    return v


def any_text(v, path, problems):
    if not isinstance(v, str):
        problems.append(Problem(path, "text", describe(v)))
        return INVALID
    return v


def boolean(v, path, problems):
    if not isinstance(v, bool):
        problems.append(Problem(path, "true or false", describe(v)))
        return INVALID
    return v


def as_is(v, path, problems):
    """Any value, unchecked here (a section its own parser checks later)."""
    return v


def choice(*options: str) -> Parser:
    def parse(v, path, problems):
        if v not in options:
            problems.append(Problem(path, "one of " + " | ".join(options), describe(v)))
            return INVALID
        return v
    return parse


def interval(lo: float, what: str, integral: bool = False) -> Parser:
    """``[a, b]`` with lo <= a < b (``integral``: whole numbers, a <= b)."""
    def parse(v, path, problems):
        kinds = (int,) if integral else (int, float)
        ok = (isinstance(v, list) and len(v) == 2 and all(isinstance(x, kinds) and not isinstance(x, bool)
                                                         and math.isfinite(x) for x in v))
        if not ok or v[0] < lo or (v[0] > v[1] if integral else v[0] >= v[1]):
            problems.append(Problem(path, what, describe(v)))
            return INVALID
        return (int(v[0]), int(v[1])) if integral else (float(v[0]), float(v[1]))
    return parse


# ---------------------------------------------------------------------------------------------
# Mappings: a table of Fields per key.

@dataclass(frozen=True)
class Field:
    parse: Parser
    default: Any  # REQUIRED for required keys
    unit: str
    doc: str




def parse_mapping(raw: Any, path: str, fields: dict[str, Field], problems: list) -> dict | None:
    """Check a mapping against ``fields``: unknown keys, missing keys, each value."""
    if not isinstance(raw, dict):
        problems.append(Problem(path or "(top level)", "a mapping", describe(raw)))
        return None
    out = {}
    for key in raw:
        if key not in fields:
            problems.append(Problem(join_path(path, key), "no such key (known: " + ", ".join(fields) + ")", "an unknown key"))
    for key, f in fields.items():
        if key in raw:
            out[key] = f.parse(raw[key], join_path(path, key), problems)
        elif f.default is REQUIRED:
            problems.append(Problem(join_path(path, key), "a value (required)", "nothing"))
            out[key] = INVALID
        else:
            out[key] = f.default
    return out


def join_path(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def list_entries(raw: Any, section: str, fields: dict[str, Field], problems: list):
    """(path, values) of each well-formed mapping of a list section (the others are problems)."""
    if not isinstance(raw, list):
        problems.append(Problem(section, "a list", describe(raw)))
        return
    for i, item in enumerate(raw):
        path = f"{section}[{i}]"
        values = parse_mapping(item, path, fields, problems)
        if values is not None and INVALID not in values.values():
            yield path, values

