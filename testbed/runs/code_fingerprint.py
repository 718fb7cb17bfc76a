"""The fingerprint of the code that makes a result: the sources of every fedgrid module a
set of entry modules imports, transitively.

``code_modules(roots)`` follows every ``import fedgrid...`` and ``from fedgrid... import``
statement (at the top of a module and inside functions alike) by reading the sources,
without importing them, and returns {module name: sha256 of its source}, the
packages on the way included (their ``__init__.py`` runs too). ``fingerprint(modules)`` is
one short hash of that map. Names, not paths, are hashed, so two checkouts of one commit
(or an installed copy of it) have the same fingerprint wherever they lie.

Two sets of roots are used:

- ``MODEL_ROOTS``: what makes a trained global model: the roles of the collect and train
  phases and both shells that drive them (the plant, its laws and physics, the agents'
  recording, features, targets and training kernel, the rounds and the strategies), the
  scenario's parsing and defaults. The model cache's key holds it (``model_cache``).
- ``RUN_ROOTS``: what makes a run's directory and metrics as well: the execute phase, the
  run pipeline under ``run`` and ``up``, the metrics. An experiment's finished run is kept
  on resume only under this same code (``testbed.tools.experiment.resume``).

A user's module outside fedgrid (a ``module:Class`` strategy) is not followed here: the
model cache hashes its source on its own.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
from functools import cache, lru_cache
from pathlib import Path

PACKAGE = "fedgrid"
MODEL_ROOTS = (
    "fedgrid.testbed.shells.phase_roles",  # the roles of every phase (collect, train)
    "fedgrid.testbed.shells.inprocess",  # testbed run's shell
    "fedgrid.testbed.shells.node",  # testbed up's shell
    "fedgrid.testbed.runs.phases",  # the phase driver: collect, merge, train
    "fedgrid.server.strategies",  # the registry of every built-in strategy
)
RUN_ROOTS = MODEL_ROOTS + (
    "fedgrid.testbed.runs.pipeline",  # testbed run
    "fedgrid.testbed.runs.orchestrator",  # testbed up
    "fedgrid.testbed.runs.run_metrics",  # metrics.json
)


@cache
def _package_dir(top: str) -> Path | None:
    """The folder of fedgrid's subpackage ``top`` (``fedgrid.plant``: ``plant/`` of an
    editable checkout), found without importing it (``find_spec`` imports only the parent,
    the ``fedgrid`` namespace)."""
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        return None
    return None if spec is None or spec.origin is None else Path(spec.origin).parent


def _origin(name: str) -> Path | None:
    """The source file of module ``name``, or None if it is not a fedgrid module with a
    source (``from fedgrid.x import y`` where y is a name, not a module). Found by path,
    without importing the packages on the way (``fedgrid.server.strategies`` would build
    every strategy)."""
    parts = name.split(".")
    if len(parts) < 2 or parts[0] != PACKAGE:
        return None
    base = _package_dir(".".join(parts[:2]))
    if base is None:
        return None
    path = base.joinpath(*parts[2:])
    for candidate in (path / "__init__.py", path.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


_FROM = re.compile(r"^[ \t]*from[ \t]+(fedgrid(?:\.\w+)*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)", re.M)
_IMPORT = re.compile(r"^[ \t]*import[ \t]+([^\n]*)", re.M)


def _imports(source: str) -> set[str]:
    """The fedgrid modules ``source`` may import, at its top or inside a function: every
    dotted prefix of an imported name, and ``package.name`` for each name of a ``from
    package import name``. Read off the text (a regular expression, ten times faster than
    walking the syntax tree); an import-like line inside a string only adds a module, which
    makes the fingerprint stricter, never looser. fedgrid has no relative imports."""
    targets: list[str] = []
    for module, names in _FROM.findall(source):
        targets.append(module)
        for part in names.strip("()").split(","):
            name = part.split("#")[0].split(" as ")[0].strip()
            if name.isidentifier():
                targets.append(f"{module}.{name}")
    for names in _IMPORT.findall(source):
        targets += [part.split(" as ")[0].strip() for part in names.split("#")[0].split(",")]
    out: set[str] = set()
    for target in targets:
        parts = target.split(".")
        if parts[0] == PACKAGE:
            out.update(".".join(parts[:i]) for i in range(2, len(parts) + 1))
    return out


@lru_cache(maxsize=8)
def code_modules(roots: tuple[str, ...] = MODEL_ROOTS) -> dict[str, str]:
    """{module: sha256 of its source (hex, 16 digits)} of ``roots`` and every fedgrid module
    they import, transitively, in name order. Read once per process."""
    seen: dict[str, str] = {}
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        origin = _origin(name)
        if origin is None:
            continue
        source = origin.read_bytes()
        seen[name] = hashlib.sha256(source).hexdigest()[:16]
        todo += sorted(_imports(source.decode()) - seen.keys())
    return dict(sorted(seen.items()))


def fingerprint(modules: dict[str, str]) -> str:
    """One hash (hex, 16 digits) of a ``code_modules`` map."""
    text = "\n".join(f"{name} {digest}" for name, digest in sorted(modules.items()))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def changed_modules(old: dict[str, str], new: dict[str, str]) -> list[str]:
    """The modules whose source differs between two maps, or that one of them lacks, in
    name order, as file-like names (``server/strategies/iiwfedavg.py``)."""
    names = sorted(n for n in old.keys() | new.keys() if old.get(n) != new.get(n))
    return [module_file(n) for n in names]


def module_file(name: str) -> str:
    """``fedgrid.server.strategies.iiwfedavg`` -> ``server/strategies/iiwfedavg.py`` (the
    checkout's folders, as the docs name them)."""
    parts = name.split(".")[1:]
    return "/".join(parts) + ".py"
