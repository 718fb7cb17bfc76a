"""``testbed cache list|prune [--cache DIR] [--all]``: the model cache's entries, and the
removal of those no run can find again (``testbed.runs.model_cache``). Pure formatting here:
``list_text`` and ``prune_text`` turn entries into lines."""

from __future__ import annotations

from pathlib import Path

from fedgrid.testbed.runs import model_cache

DEFAULT_CACHE = model_cache.cache_in(Path("logs"))  # where testbed run and up keep it by default


def _state(e: model_cache.Entry) -> str:
    if not e.complete or not e.material:
        return "incomplete"
    return "current" if e.current() else "stale (other code)"


def _size(n: int) -> str:
    return f"{n / 1024:.0f} kB" if n < 1024 * 1024 else f"{n / 1024 / 1024:.1f} MB"


def list_text(root: Path) -> str:
    """One line per entry, newest first: key, state, the scenario that trained it, when,
    strategy, rounds, seed, size; a stale entry was trained by code other than this one's."""
    found = model_cache.entries(root)
    if not found:
        return f"{root}: no cached models"
    lines = [f"{root}: {len(found)} cached models", "| key | state | scenario | stored | strategy | rounds | seed | size |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for e in found:
        fed = e.material.get("federation", {})
        lines.append(f"| {e.key} | {_state(e)} | {e.made.get('scenario', '-')} | {e.made.get('stored', '-')[:19]} | "
                     f"{fed.get('strategy', '-')} | {fed.get('rounds', '-')} | {e.material.get('seed', '-')} | "
                     f"{_size(e.size)} |")
    return "\n".join(lines)


def prune_text(root: Path, everything: bool) -> str:
    """Remove the stale and incomplete entries (``everything``: all) and say which."""
    removed = model_cache.prune(root, everything)
    if not removed:
        return f"{root}: nothing to prune ({len(model_cache.entries(root))} current entries kept)"
    lines = [f"removed {e.key} ({_state(e)}, {e.made.get('scenario', '-')}, {_size(e.size)})" for e in removed]
    return "\n".join(lines + [f"{root}: {len(removed)} removed, {len(model_cache.entries(root))} kept"])
