"""The layers of the code run one way (docs/ARCHITECTURE.md, "Layers"): every module's
imports, parsed with ``ast``, name only its own layer or lower ones; an import inside a
function is only for a heavy optional module, never to hide a cycle."""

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
# heavy or optional: imported where they are used (networkx: 0.2 s of every process's start-up
# for the hop tables only a few of them compute; cryptography: 0.2 s, for TLS certificates only)
HEAVY = {"torch", "zenoh", "matplotlib", "rich", "ray", "networkx", "cryptography"}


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
def imports(path: Path, module: str) -> tuple[tuple[str, int, bool], ...]:
    """(imported module, line, inside a function) for every import of ``path``."""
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
            names = [base]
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


def heavy_modules() -> set[str]:
    """HEAVY, and every project module that imports a heavy one at its top level (e.g. the
    torch module ``fedgrid.agents.chebykan``; the training kernel is numba, so
    ``fedgrid.agents.training`` is not)."""
    top = {module: {name for name, _, local in imports(path, module) if not local} for path, module in modules()}
    heavy = set(HEAVY)
    grew = True
    while grew:
        new = {m for m, names in top.items() if m not in heavy and any(n in heavy or n.split(".")[0] in HEAVY
                                                                          for n in names)}
        heavy |= new
        grew = bool(new)
    return heavy


def test_imports_inside_functions_are_only_for_heavy_optional_modules():
    heavy = heavy_modules()
    assert "fedgrid.agents.chebykan" in heavy and "fedgrid.plant.model" not in heavy
    assert "fedgrid.agents.training" not in heavy
    bad = []
    for path, module in modules():
        for name, line, local in imports(path, module):
            if local and name.split(".")[0] not in HEAVY and name not in heavy:
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {name} inside a function")
    assert not bad, "\n".join(bad)


def test_the_layer_check_sees_a_violation(tmp_path):
    """The check itself: an upward import and a local project import are found."""
    f = tmp_path / "m.py"
    f.write_text("from fedgrid.testbed.tools.cli import main\n\ndef g():\n    from fedgrid.plant import network\n")
    found = list(imports(f, "fedgrid.plant.m"))
    assert ("fedgrid.testbed.tools.cli", 1, False) in found and ("fedgrid.plant", 4, True) in found
    assert layer_of("fedgrid.testbed.tools.cli") > layer_of("fedgrid.plant.m")
