"""Where numba keeps the compiled kernels: a directory keyed by the sources they come from.

numba's own cache (``cache=True``) checks only the file of the function it loads: a cached
kernel that calls, or reads a constant of, a function in another file keeps the old code
after that file changes (``plant.control``'s cached CPFL law kept ``dynamics``' old
``sin``/``cos``). So the cache directory is named by the sha256 of every module a kernel can
reach: the ``.py`` files directly in ``plant/`` and ``agents/`` (the kernels live there and
import only from there; their ``roles/`` subpackages hold none). A process sees kernels
compiled from the sources it imports, or compiles them afresh.
The directory: ``$NUMBA_CACHE_DIR/fedgrid-<key>`` if the variable is set (its own
``fedgrid-*`` part replaced, so that child processes keep their parent's), else
``$XDG_CACHE_HOME/fedgrid/numba/fedgrid-<key>`` (``~/.cache`` by default). Older keys'
directories stay behind; deleting them is always safe.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PREFIX = "fedgrid-"
PACKAGES = ("plant", "agents")  # the folders (package-dir of pyproject) whose modules hold the kernels


def source_key(root: Path | None = None) -> str:
    """sha256 (16 hex digits) of the ``.py`` files directly in ``PACKAGES``: names and bytes."""
    root = root or Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pkg in PACKAGES:
        base = root / pkg
        for path in sorted(base.glob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir(environ=os.environ) -> Path:
    """The numba cache directory of these sources (see the module's docstring)."""
    base = environ.get("NUMBA_CACHE_DIR")
    if base:
        p = Path(base)
        root = p.parent if p.name.startswith(PREFIX) else p
    else:
        root = Path(environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fedgrid" / "numba"
    return root / f"{PREFIX}{source_key()}"


def use_source_keyed_cache() -> None:
    """Point numba's cache at ``cache_dir()`` (before any kernel is decorated; also for the
    processes this one starts, through ``NUMBA_CACHE_DIR``)."""
    d = str(cache_dir())
    os.environ["NUMBA_CACHE_DIR"] = d
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba already imported: its configuration read the variable before
        config.CACHE_DIR = d
