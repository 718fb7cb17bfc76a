"""The layers of the code run one way (docs/ARCHITECTURE.md, "Layers"): every module's
imports, parsed with ``ast``, name only its own layer or lower ones; an import inside a
function is only for a heavy optional package, or a project module that loads one at its
top, never to hide a cycle. Which modules are heavy is computed (transitively, through
every top-level import and the packages a module's import runs) and stated here, so that
a heavy import at a module's top shows as a change of that set, not as a rule that
silently allows more. ``tests/system/test_role_imports.py`` checks the same in a role
process's ``sys.modules``."""

import ast
from functools import cache
from pathlib import Path

from tests.support import ROOT

FOLDERS = {"plant": "fedgrid.plant", "agents": "fedgrid.agents", "server": "fedgrid.server", "testbed": "fedgrid.testbed"}

# lowest first; a module belongs to the longest prefix that names it
LAYERS = [
    ("physics", ["fedgrid.plant"]),
    ("cores", ["fedgrid.agents", "fedgrid.server"]),
    ("contracts", ["fedgrid.testbed.contracts"]),
    ("roles", ["fedgrid.plant.roles", "fedgrid.agents.roles", "fedgrid.server.roles"]),
    ("shells", ["fedgrid.testbed.shells"]),
    ("runs", ["fedgrid.testbed.runs"]),
    ("tools", ["fedgrid.testbed.tools", "fedgrid.testbed"]),
]
# heavy or optional: imported where they are used (networkx: 0.2-0.8 s of a process's start-up,
# for the hop tables a few strategies compute and `testbed case import`'s fault library;
# cryptography: 0.2 s, for TLS certificates only)
HEAVY = {"torch", "zenoh", "matplotlib", "rich", "ray", "networkx", "cryptography"}

# The project modules that load a heavy package when imported (computed: ``heavy_modules``).
# Only these may be imported inside a function. A module joins by importing a heavy package,
# or one of these, at its top; then everything that imports it at its top joins too.
HEAVY_MODULES = {
    "fedgrid.agents.chebykan",  # torch: the reference ChebyKAN of the tests, never a role's
    "fedgrid.testbed.shells.certs",  # cryptography: TLS certificates (the bus, router-config)
    "fedgrid.testbed.tools.cli",  # rich: the command line's tables
}


def layer_of(module: str) -> int:
    best, level = "", None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > len(best):
                best, level = p, i
    assert level is not None, f"{module} is in no layer"
    return level


@cache
def modules() -> tuple[tuple[Path, str], ...]:
    return tuple(_modules())


def _modules():
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            yield path, ".".join([package, *parts])


@cache
def module_names() -> frozenset[str]:
    return frozenset(m for _, m in modules())


@cache
def imports(path: Path, module: str) -> tuple[tuple[str, int, bool], ...]:
    """(imported module, line, inside a function) for every import of ``path``; ``from P
    import N`` names P, and P.N too where that is a project module (``from fedgrid.agents
    import chebykan`` imports the torch module)."""
    return tuple(_imports(path, module))


def _imports(path: Path, module: str):
    tree = ast.parse(path.read_text())
    in_function = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            in_function |= {id(n) for n in ast.walk(node) if n is not node}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative
                pkg = module.split(".")[: -node.level] if not path.name == "__init__.py" else module.split(".")[: len(module.split(".")) - node.level + 1]
                base = ".".join(pkg + ([base] if base else []))
            names = [base, *(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in module_names())]
        else:
            continue
        for name in names:
            yield name, node.lineno, id(node) in in_function


def test_every_module_is_in_a_layer():
    found = list(modules())
    assert len(found) > 40
    for _, module in found:
        layer_of(module)


def test_no_module_imports_a_higher_layer():
    bad = []
    for path, module in modules():
        mine = layer_of(module)
        for name, line, _ in imports(path, module):
            if name.startswith("fedgrid."):
                theirs = layer_of(name)
                if theirs > mine:
                    bad.append(f"{path.relative_to(ROOT)}:{line}: {LAYERS[mine][0]} module {module} imports "
                               f"{LAYERS[theirs][0]} module {name}")
    assert not bad, "\n".join(bad)


def _packages(name: str) -> list[str]:
    """The project packages whose ``__init__`` importing ``name`` runs, and ``name``."""
    parts = name.split(".")
    return [p for p in (".".join(parts[:i]) for i in range(2, len(parts) + 1)) if p in module_names()]


def top_imports() -> dict[str, set[str]]:
    """What importing each project module runs at once: its top-level imports (and their
    packages), and its own packages' ``__init__``."""
    top = {}
    for path, module in modules():
        names = {name for name, _, local in imports(path, module) if not local}
        top[module] = {n for n in names if n.split(".")[0] != "fedgrid"} | {
            p for n in names for p in _packages(n)} | set(_packages(module)[:-1])
    return top


def heavy_modules() -> set[str]:
    """The project modules whose import loads a heavy package (``HEAVY``), directly or
    through any chain of top-level imports (e.g. the torch module ``fedgrid.agents.chebykan``;
    the training kernel is numba, so ``fedgrid.agents.training`` is not)."""
    top = top_imports()
    heavy: set[str] = set()
    grew = True
    while grew:
        new = {m for m, names in top.items() if m not in heavy
               and any(n in heavy or n.split(".")[0] in HEAVY for n in names)}
        heavy |= new
        grew = bool(new)
    return heavy


def _why_heavy(module: str) -> str:
    """The shortest chain of top-level imports from ``module`` to a heavy package."""
    top, paths = top_imports(), {module: [module]}
    queue = [module]
    while queue:
        m = queue.pop(0)
        for n in sorted(top.get(m, ())):
            if n.split(".")[0] in HEAVY:
                return " -> ".join([*paths[m], n])
            if n not in paths and n in top:
                paths[n] = [*paths[m], n]
                queue.append(n)
    return module


def test_the_heavy_modules_are_the_few_that_need_a_heavy_package():
    """A role, a contract or a core module that loads networkx, zenoh, torch ... at its top
    would make every process that imports it pay for it, and would let any module import
    it inside a function: the set is stated, and a module that joins it is named with
    the chain of imports that put it there."""
    heavy = heavy_modules()
    assert "fedgrid.agents.chebykan" in heavy and "fedgrid.plant.model" not in heavy
    assert "fedgrid.agents.training" not in heavy
    joined = sorted(heavy - HEAVY_MODULES)
    assert not joined, "heavy at import (move the heavy import into the function that needs it):\n" + "\n".join(
        _why_heavy(m) for m in joined)
    assert heavy == HEAVY_MODULES, f"no longer heavy (drop them from HEAVY_MODULES): {sorted(HEAVY_MODULES - heavy)}"
    assert len(heavy) < 0.05 * len(modules())


def test_no_role_nor_anything_below_it_is_heavy_but_the_torch_reference():
    roles = LAYERS.index(next(layer for layer in LAYERS if layer[0] == "roles"))
    below = {m for _, m in modules() if layer_of(m) <= roles}
    assert heavy_modules() & below == {"fedgrid.agents.chebykan"}


def test_imports_inside_functions_are_only_for_heavy_optional_modules():
    """A function-local import loads a heavy package, or a module of ``HEAVY_MODULES``."""
    heavy = heavy_modules()
    statements: dict[tuple[Path, int], set[str]] = {}
    for path, module in modules():
        for name, line, local in imports(path, module):
            if local:
                statements.setdefault((path, line), set()).add(name)
    bad = [f"{path.relative_to(ROOT)}:{line}: imports {', '.join(sorted(names))} inside a function (not heavy: "
           "import it at the top)" for (path, line), names in sorted(statements.items())
           if not any(n.split(".")[0] in HEAVY or n in heavy for n in names)]
    assert not bad, "\n".join(bad)


def test_the_layer_check_sees_a_violation(tmp_path):
    """The check itself: an upward import and a local project import are found."""
    f = tmp_path / "m.py"
    f.write_text("from fedgrid.testbed.tools.cli import main\n\ndef g():\n    from fedgrid.plant import network\n")
    found = list(imports(f, "fedgrid.plant.m"))
    assert ("fedgrid.testbed.tools.cli", 1, False) in found and ("fedgrid.plant", 4, True) in found
    assert ("fedgrid.plant.network", 4, True) in found
    assert layer_of("fedgrid.testbed.tools.cli") > layer_of("fedgrid.plant.m")
