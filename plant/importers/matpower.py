"""MATPOWER case files (``.m``, e.g. ``case39.m`` or ``case14.m`` as MATPOWER and PYPOWER
publish them): ``mpc.baseMVA`` and the ``mpc.bus``, ``mpc.gen`` and ``mpc.branch`` matrices.

The matrices are read as MATLAB writes them: ``[`` ... ``]``, a row ends with ``;`` or the end
of a line (unless the line ends with the continuation ``...``), values are separated by
blanks or commas, ``%`` starts a comment, blank lines are nothing. ``bus`` needs 13 columns
(more, e.g. an OPF's results, are ignored), ``gen`` 10 to 21 and more (missing ones are 0),
``branch`` 11 to 13 and more (ANGMIN, ANGMAX default -360, 360). The old version-1 format
(``baseMVA = ...; bus = [...]`` without ``mpc.``) is read too. Other fields (``gencost``,
``bus_name``, ...) are ignored; a file that changes the matrices with MATLAB code
(``mpc.bus(:, 3) = ...``) is refused.

Units are MATPOWER's (plant/data/ieee39/README.md). A MATPOWER case holds no dynamic data:
its machines come from a ``.dyr`` matched by bus number (machine IDs "1", "2", ... for the
generators of one bus in row order), and GENCLS records cannot be used (their x'_d is the
ZSORCE of a PSS/E generator record, which MATPOWER does not have).
"""

from __future__ import annotations

import re

from fedgrid.plant.importers.parsed import GEN_COLUMNS, PowerFlowData, SourceBranch, SourceBus, SourceGenerator
from fedgrid.plant.importers.records import parse_number
from fedgrid.plant.network import CaseError

MIN_COLUMNS = {"bus": 13, "gen": 10, "branch": 11}


def _code(line: str) -> str:
    """``line`` without its ``%`` comment (a ``%`` inside a quoted string stays)."""
    quoted = False
    for i, c in enumerate(line):
        if c == "'":
            quoted = not quoted
        elif c == "%" and not quoted:
            return line[:i]
    return line


def _matrix(lines: list[str], field: str, name: str) -> list[tuple[list[float], int]]:
    """The rows of matrix ``field`` with their line numbers."""
    pattern = re.compile(rf"(?:\bmpc\.|(?<![\w.])){field}\s*=\s*\[")
    found = next(((no, m) for no, line in enumerate(lines) if (m := pattern.search(line))), None)
    if found is None:
        raise CaseError(f"{name}: no mpc.{field} matrix")
    start, m = found
    rows: list[tuple[list[float], int]] = []
    row: list[float] = []
    text = lines[start][m.end():]
    while True:
        cont = "..." in text
        if cont:
            text = text[: text.index("...")]
        end = text.find("]")
        segment = text if end < 0 else text[:end]
        parts = segment.split(";")
        for k, part in enumerate(parts):
            for token in re.split(r"[\s,]+", part.strip()):
                if token:
                    try:
                        row.append(parse_number(token))
                    except ValueError:
                        raise CaseError(f"{name}:{start + 1}: mpc.{field}: {token[:20]!r} is not a finite number") from None
            if k < len(parts) - 1 or not cont:
                if row:
                    rows.append((row, start + 1))
                row = []
        if end >= 0:
            if text[end + 1:].strip() not in ("", ";"):
                raise CaseError(f"{name}:{start + 1}: mpc.{field}: unexpected text after ']'")
            return rows
        start += 1
        if start >= len(lines):
            raise CaseError(f"{name}: mpc.{field} has no closing ']'")
        text = lines[start]


def _table(lines: list[str], field: str, name: str) -> list[tuple[list[float], int]]:
    rows = _matrix(lines, field, name)
    if not rows:
        raise CaseError(f"{name}: mpc.{field} is empty")
    width = len(rows[0][0])
    for values, no in rows:
        if len(values) != width:
            raise CaseError(f"{name}:{no}: mpc.{field} row with {len(values)} values, the first has {width}")
    if width < MIN_COLUMNS[field]:
        raise CaseError(f"{name}:{rows[0][1]}: mpc.{field} has {width} columns, at least {MIN_COLUMNS[field]} needed")
    return rows


def _whole(value: float, what: str, where: str) -> int:
    if value != int(value):
        raise CaseError(f"{where}: {what} {value:g} is not a whole number")
    return int(value)


def read_matpower(text: str, name: str = "case.m") -> PowerFlowData:
    """The power-flow data of a MATPOWER ``.m`` file's ``text`` (``name`` for messages)."""
    lines = [_code(line) for line in text.splitlines()]
    for no, line in enumerate(lines, 1):
        if re.search(r"\bmpc\.(bus|gen|branch)\s*\(", line):
            raise CaseError(f"{name}:{no}: changes a matrix with MATLAB code (not read)")
    base = None
    for no, line in enumerate(lines, 1):
        m = re.search(r"(?:\bmpc\.|(?<![\w.]))baseMVA\s*=\s*([^;]*)", line)
        if m:
            try:
                base = parse_number(m.group(1))
            except ValueError:
                raise CaseError(f"{name}:{no}: baseMVA {m.group(1).strip()[:20]!r} is not a number") from None
            break
    if base is None:
        raise CaseError(f"{name}: no mpc.baseMVA")
    if base <= 0:
        raise CaseError(f"{name}: baseMVA must be positive, not {base:g}")
    buses = []
    for values, no in _table(lines, "bus", name):
        where = f"{name}:{no} (mpc.bus)"
        row = list(values[:13])
        row[0] = _whole(row[0], "bus number", where)
        row[1] = _whole(row[1], "bus type", where)
        row[6], row[10] = _whole(row[6], "area", where), _whole(row[10], "zone", where)
        buses.append(SourceBus(tuple(row), where))
    gens = []
    per_bus: dict[int, int] = {}
    for values, no in _table(lines, "gen", name):
        where = f"{name}:{no} (mpc.gen)"
        row = (list(values) + [0.0] * len(GEN_COLUMNS))[: len(GEN_COLUMNS)]
        bus = _whole(row[0], "bus number", where)
        row[0] = bus
        per_bus[bus] = per_bus.get(bus, 0) + 1
        on = row[7] > 0
        row[7] = 1 if on else 0
        gens.append(SourceGenerator(bus=bus, id=str(per_bus[bus]), row=tuple(row), in_service=on,
                                    mbase=row[6] if row[6] > 0 else base, zsorce_x=None, where=where))
    branches = []
    for values, no in _table(lines, "branch", name):
        where = f"{name}:{no} (mpc.branch)"
        row = list(values[:13]) + [-360.0, 360.0][len(values[:13]) - 11:]
        row[0], row[1] = _whole(row[0], "fbus", where), _whole(row[1], "tbus", where)
        row[10] = 1 if row[10] > 0 else 0
        if row[2] == 0 and row[3] == 0:
            raise CaseError(f"{where}: branch {row[0]}-{row[1]} has zero impedance")
        branches.append(SourceBranch(tuple(row), "", where))
    title = next((m.group(1) for line in text.splitlines()[:5] if (m := re.match(r"\s*function\s+.*?=\s*(\w+)", line))),
                 "")
    return PowerFlowData(source=name, format="MATPOWER case", base_mva=base, frequency_hz=None, title=title,
                         buses=tuple(buses), generators=tuple(gens), branches=tuple(branches),
                         rules=("MATPOWER case: bus, gen and branch rows as they are; generators of one bus get the "
                                "machine IDs 1, 2, ... in row order",))
