"""The docs say what the code is, and a test fails on an omission.

- docs/ARCHITECTURE.md, "Layers": every module of the project (``test_layers.modules()``) is
  named in the row of its layer, and every name there is a module. The grammar of a
  "modules" cell, as the note under the table states it:

  - a folder in backticks, ``plant/*.py``, ``testbed/shells/`` or ``server/strategies/**``,
    opens that folder (an optional ``:`` may follow it); ``/**`` names every module under the
    folder at once; a file in backticks, ``server/rounds.py``, names that one module;
  - after a folder, a bare word names the module of that stem in the folder (``inbox``:
    ``testbed/shells/inbox.py``); ``word/`` names the subfolder, and the parentheses right
    after it hold the stems of its modules (``scenario/ (fields, yaml_file, ...)``);
  - any other parentheses say what a module or folder does, and are not read; besides names
    only ``,``, ``;``, ``:`` and ``and`` may stand between them;
  - a package's ``__init__.py`` is named by its folder; one that holds only a docstring,
    imports and ``__all__`` need not be.
- ARCHITECTURE, "Extension points": every entry of a registry the code has (strategies,
  attacks, control modes and sources, shipped cases, phases) is named in backticks in its
  bullet, read from the registry object itself.
- docs/results.md: every table has one header row, and is preceded, within its section, by a
  provenance line ``Command: `...` · seeds: N ... · commit: <hash>``.
- README.md: no suite duration beside a commit hash (timings age; git and CI keep them), and
  its links into docs/results.md name headings that exist.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from tests.support import ROOT
from tests.unit.test_layers import LAYERS, layer_of, modules
from tests.unit.test_readme import LINK, anchors, prose_lines

ARCHITECTURE = ROOT / "docs" / "ARCHITECTURE.md"
RESULTS = ROOT / "docs" / "results.md"
README = ROOT / "README.md"


def section(path: Path, heading: str) -> list[str]:
    """The lines of the ``## heading`` section (up to the next ``## ``)."""
    lines = path.read_text().splitlines()
    start = lines.index(f"## {heading}")
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    return lines[start + 1:end]


def cells(row: str) -> list[str]:
    """A markdown table row's cells (``\\|`` inside a cell is a literal bar)."""
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", row.strip().strip("|"))]


# --- the Layers table -------------------------------------------------------------------

def module_path(path: Path) -> str:
    """A module's file as the docs write it: ``testbed/shells/inbox.py``."""
    return path.relative_to(ROOT).as_posix()


def holds_code(path: Path) -> bool:
    """An ``__init__.py`` with more than a docstring, imports and ``__all__``."""
    body = ast.parse(path.read_text()).body
    for i, node in enumerate(body):
        if i == 0 and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            continue
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and all(
                isinstance(t, ast.Name) and t.id == "__all__" for t in (node.targets if isinstance(node, ast.Assign) else [node.target])):
            continue
        return True
    return False


TOKEN = re.compile(r"\s*(`[^`]*`|[A-Za-z_][A-Za-z0-9_]*/?|<[a-z]+>/|[(),;:]|\S)")


class Grammar(ValueError):
    pass


def named(cell: str) -> tuple[set[str], set[str]]:
    """The files (``plant/network.py``, ``plant/roles/__init__.py``) and the whole folders
    (``server/strategies/``) a "modules" cell names, by the grammar of the module docstring."""
    files: set[str] = set()
    whole: set[str] = set()
    tokens = [t for t in TOKEN.findall(cell) if t.strip()]

    def prose(i: int) -> int:
        """Skip the parenthesized text opened at tokens[i] == "("; return the index after it."""
        depth = 0
        while i < len(tokens):
            depth += {"(": 1, ")": -1}.get(tokens[i], 0)
            i += 1
            if depth == 0:
                return i
        raise Grammar(f"unclosed parenthesis in {cell!r}")

    def stems(i: int, folder: str | None, closing: bool) -> int:
        """Read names of ``folder`` from tokens[i] until the cell's end (or, when ``closing``,
        the ``)`` that ends the list); return the index after it."""
        while i < len(tokens):
            t = tokens[i]
            if t == ")" and closing:
                return i + 1
            if t in (",", ";", ":", "and"):
                i += 1
            elif t.startswith("`"):
                path = t.strip("`")
                if path.endswith("/**"):
                    folder = path[:-2]
                    whole.add(folder)
                    files.add(folder + "__init__.py")
                elif path.endswith("/*.py") or path.endswith("/"):
                    folder = path.removesuffix("*.py")
                    files.add(folder + "__init__.py")
                elif path.endswith(".py"):
                    files.add(path)
                else:
                    raise Grammar(f"{t} is neither a folder nor a module (what a module does goes in parentheses after it)")
                i += 1
                if i < len(tokens) and tokens[i] == "(":
                    i = prose(i)
            elif re.fullmatch(r"[A-Za-z_]\w*/|<[a-z]+>/", t):
                if folder is None:
                    raise Grammar(f"subfolder {t} before any folder")
                sub = folder + t
                files.add(sub + "__init__.py")
                i += 1
                if i < len(tokens) and tokens[i] == "(":
                    i = stems(i + 1, sub, True)
            elif re.fullmatch(r"[A-Za-z_]\w*", t):
                if folder is None:
                    raise Grammar(f"module {t} before any folder")
                files.add(f"{folder}{t}.py")
                i += 1
                if i < len(tokens) and tokens[i] == "(":
                    i = prose(i)
            elif t == "(":
                i = prose(i)
            else:
                raise Grammar(f"{t!r} between the names (what a module does goes in parentheses after it)")
        if closing:
            raise Grammar(f"unclosed parenthesis in {cell!r}")
        return i

    stems(0, None, False)
    return files, whole


def layers_table() -> dict[str, str]:
    """Layer name -> its "modules" cell."""
    rows = [line for line in section(ARCHITECTURE, "Layers") if line.startswith("|")]
    assert cells(rows[0])[:2] == ["layer", "modules"], rows[0]
    return {cells(r)[0]: cells(r)[1] for r in rows[2:]}


def test_the_layers_table_has_a_row_per_layer_in_order():
    assert list(layers_table()) == [name for name, _ in LAYERS]


def test_the_layer_cells_follow_the_grammar():
    bad = []
    for layer, cell in layers_table().items():
        try:
            named(cell)
        except Grammar as exc:
            bad.append(f'row "{layer}": {exc}')
    assert not bad, "\n".join(bad)


def test_every_module_is_named_in_the_row_of_its_layer():
    table = {layer: named(cell) for layer, cell in layers_table().items()}
    where: dict[str, list[str]] = {}
    for layer, (files, _) in table.items():
        for f in files:
            where.setdefault(f, []).append(layer)
    missing = []
    for path, module in modules():
        rel = module_path(path)
        if path.name == "__init__.py" and not holds_code(path):
            continue
        layer = LAYERS[layer_of(module)][0]
        files, whole = table[layer]
        ok = rel in files or any(rel.startswith(w) for w in whole)
        if not ok:
            other = where.get(rel) or [name for name, (_, w) in table.items() if any(rel.startswith(x) for x in w)]
            hint = f" (it is named in row \"{', '.join(other)}\")" if other else ""
            missing.append(f'{rel} ({module}) is not named in the Layers row "{layer}"{hint}')
    assert not missing, "docs/ARCHITECTURE.md, \"Layers\":\n" + "\n".join(missing)


def test_every_name_in_the_layers_table_is_a_module():
    real = {module_path(p) for p, _ in modules()}
    folders = {module_path(p.parent) + "/" for p, _ in modules()}
    stale = []
    for layer, cell in layers_table().items():
        files, whole = named(cell)
        for f in sorted(files):
            if "<" in f:  # plant/data/<case>/: a folder per case
                pattern = re.escape(f).replace(re.escape("<case>"), "[a-z0-9_]+")
                if not any(re.fullmatch(pattern, r) for r in real):
                    stale.append(f'row "{layer}": {f} matches no module')
            elif f not in real and not (f.endswith("__init__.py") and f.removesuffix("__init__.py") in folders):
                stale.append(f'row "{layer}": {f} is no module')
        for w in sorted(whole):
            if w not in folders:
                stale.append(f'row "{layer}": {w} is no folder')
    assert not stale, "docs/ARCHITECTURE.md, \"Layers\":\n" + "\n".join(stale)


def test_the_grammar_reads_the_forms_the_table_uses():
    files, whole = named("`plant/*.py`: network, portable_math (`sin` of `+ - *`), atomic_file; "
                         "importers/ (records, tables); `server/rounds.py`, `server/strategies/**` (one per class)")
    assert files == {"plant/__init__.py", "plant/network.py", "plant/portable_math.py", "plant/atomic_file.py",
                     "plant/importers/__init__.py", "plant/importers/records.py", "plant/importers/tables.py",
                     "server/rounds.py", "server/strategies/__init__.py"}
    assert whole == {"server/strategies/"}
    files, _ = named("`testbed/tools/`: experiment/ (file_format, figures (the tables, pure), runners), jobs and "
                     "experiment_job (the job processes)")
    assert files == {"testbed/tools/__init__.py", "testbed/tools/experiment/__init__.py",
                     "testbed/tools/experiment/file_format.py", "testbed/tools/experiment/figures.py",
                     "testbed/tools/experiment/runners.py", "testbed/tools/jobs.py", "testbed/tools/experiment_job.py"}
    for bad in ("`testbed/runs/`: phases - the one phase driver", "network, powerflow", "`plant/*.py`: `Mode`"):
        with pytest.raises(Grammar):
            named(bad)


# --- the registries ---------------------------------------------------------------------

def registries() -> dict[str, dict[str, list[str]]]:
    """Extension point -> {registry: its entries}, read from the registry objects (light
    modules only: none of them imports torch, Zenoh or networkx)."""
    from fedgrid.plant.laws import BUILT_IN
    from fedgrid.plant.modes import Mode, Source
    from fedgrid.plant.network import SHIPPED_CASES
    from fedgrid.server.strategies import REGISTRY
    from fedgrid.testbed.contracts.adversaries import ATTACKS
    from fedgrid.testbed.contracts.names import Phase

    return {
        "Strategies": {"server.strategies.REGISTRY": list(REGISTRY)},
        "Attacks": {"testbed.contracts.adversaries.ATTACKS": list(ATTACKS)},
        "Controllers": {"plant.modes.Mode": [m.value for m in Mode], "plant.modes.Source": [s.value for s in Source],
                        "plant.laws.LAWS": [str(m) for m in BUILT_IN]},
        "Network cases": {"plant.network.SHIPPED_CASES": list(SHIPPED_CASES)},
        "Names": {"testbed.contracts.names.Phase": [p.value for p in Phase]},
    }


def extension_points() -> dict[str, str]:
    """Bullet title -> the bullet's text, of ARCHITECTURE's "Extension points"."""
    out, title = {}, None
    for line in section(ARCHITECTURE, "Extension points"):
        m = re.match(r"- \*\*(.+?)\*\*", line)
        if m:
            title = m.group(1)
            out[title] = line
        elif title and line.startswith("  "):
            out[title] += " " + line.strip()
        else:
            title = None
    return out


def test_every_registry_entry_is_in_the_extension_points():
    points = extension_points()
    missing = []
    for title, regs in registries().items():
        assert title in points, f'ARCHITECTURE, "Extension points": no bullet **{title}**'
        text = set(re.findall(r"`([^`]+)`", points[title]))
        for registry, entries in regs.items():
            gone = [e for e in entries if e not in text]
            if gone:
                missing.append(f"**{title}**: {registry} entries not named: {', '.join(gone)}")
    assert not missing, 'docs/ARCHITECTURE.md, "Extension points":\n' + "\n".join(missing)


def test_the_registries_are_read_whole():
    regs = registries()
    assert len(regs["Strategies"]["server.strategies.REGISTRY"]) >= 18
    assert "flood" in regs["Attacks"]["testbed.contracts.adversaries.ATTACKS"]


# --- docs/results.md ----------------------------------------------------------------------

SEPARATOR = re.compile(r"^\|(\s*:?-{3,}:?\s*\|)+\s*$")
PROVENANCE = re.compile(r"^Command: `[^`]+`.* · seeds: (\d+|none)\b.* · commit: [0-9a-f]{7,40}\b")


def tables(path: Path):
    """(first line number, heading above, the rows) of every markdown table outside code."""
    heading, rows, start, fenced = "", [], 0, False
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
        text = line.strip()
        if not fenced and text.startswith("|"):
            if not rows:
                start = n
            rows.append(text)
            continue
        if rows:
            yield start, heading, rows
            rows = []
        if not fenced and line.startswith("#"):
            heading = line.lstrip("#").strip()
    if rows:
        yield start, heading, rows


def test_every_results_table_has_one_header_row():
    bad = []
    for start, heading, rows in tables(RESULTS):
        if len(rows) < 2 or not SEPARATOR.match(rows[1]):
            bad.append(f"line {start} ({heading}): no header row")
            continue
        width = len(cells(rows[0]))
        for i, row in enumerate(rows[2:], start + 2):
            if SEPARATOR.match(row) or cells(row)[0] == "":
                bad.append(f"line {i} ({heading}): a second header or separator inside the table")
            elif len(cells(row)) != width:
                bad.append(f"line {i} ({heading}): {len(cells(row))} cells where the header has {width}")
    assert not bad, "docs/results.md:\n" + "\n".join(bad)


def test_every_results_table_states_its_command_seeds_and_commit():
    lines = RESULTS.read_text().splitlines()
    bad = []
    for start, heading, _ in tables(RESULTS):
        above = []
        for line in reversed(lines[:start - 1]):
            if line.startswith("#"):
                break
            above.append(line.strip().removeprefix("- "))
        if not any(PROVENANCE.match(line) for line in above):
            bad.append(f"line {start} ({heading}): no 'Command: `...` · seeds: N · commit: HASH' line above it in its section")
    assert not bad, "docs/results.md:\n" + "\n".join(bad)


# --- README -------------------------------------------------------------------------------

HASH = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")
DURATION = re.compile(r"\b\d+(\.\d+)?\s*(min|s|h)\b")


def test_the_readme_has_no_dated_timings():
    """A paragraph of the README that gives a duration and a commit hash is a measurement of
    one day's machine: results.md states measurements, the README says what things do."""
    paragraphs = re.split(r"\n\s*\n", "\n".join(prose_lines(README)))
    bad = [p.strip().splitlines()[0] for p in paragraphs if HASH.search(p) and DURATION.search(p)]
    assert not bad, "README.md: a duration beside a commit hash:\n" + "\n".join(bad)


def test_the_readme_timing_rule_sees_a_dated_timing():
    assert HASH.search("26 min 30 s on this machine at e9afa4e") and DURATION.search("26 min 30 s")
    assert not HASH.search("IEEE 39, 2-4 minutes, testbed")


def test_the_readmes_links_into_results_name_its_headings():
    targets = [t for line in prose_lines(README) for t in LINK.findall(line) if t.startswith("docs/results.md#")]
    assert targets
    have = anchors(RESULTS)
    broken = [t for t in targets if t.partition("#")[2] not in have]
    assert not broken, f"README.md links to headings results.md does not have: {broken}"
