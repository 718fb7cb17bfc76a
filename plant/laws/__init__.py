"""The control laws, as a registry (one module each, the table's columns in ``base``), that the
scenario schema, its validation, the roles, the reference loop, the report and the docs read.

Built in: ``none``, ``dpfl``, ``cpfl`` (the paper's) and ``nn`` (the learned model). A
scenario may deploy its own law as ``package.module:Class`` (a ``ControlLaw`` subclass,
importable where the processes run): resolving it registers it under its ``name`` with its
trajectory code, in every process that loads the scenario. The formulas the built-ins share
are in ``formulas``; the references they pull to in ``plant.setpoint_reference``.
"""

from __future__ import annotations

from fedgrid.plant.laws.base import USER_CODES, ControlLaw, LocalInputs
from fedgrid.plant.laws.cpfl import Cpfl
from fedgrid.plant.laws.dpfl import Dpfl
from fedgrid.plant.laws.formulas import dpfl, feedback_linearizing
from fedgrid.plant.laws.nn import Learned
from fedgrid.plant.laws.none import NoControl
from fedgrid.plant.modes import SOURCE_CODE, Source
from fedgrid.plant.user_classes import import_class

__all__ = ["BUILT_IN", "LAWS", "USER_CODES", "ControlLaw", "LawError", "LocalInputs", "dpfl", "feedback_linearizing",
           "resolve", "source_colour", "source_name", "table"]

LAWS: dict[str, type[ControlLaw]] = {cls.name: cls for cls in (Cpfl, Dpfl, Learned, NoControl)}
"""Every law known in this process by name: the built-ins, then the users' as they are resolved."""
BUILT_IN = tuple(LAWS)
_BY_SPEC: dict[str, type[ControlLaw]] = {}  # "module:Class" -> its class
_NAMES_BY_CODE: dict[int, str] = {s.code: s.value for s in Source}  # trajectory.source codes, the built-ins' and missing's
_COLOURS: dict[int, str] = {cls.code: cls.colour for cls in LAWS.values()} | {Source.MISSING.code: "#000000"}


class LawError(ValueError):
    pass


def resolve(spec: str) -> type[ControlLaw]:
    """The law a scenario names: a registered name, or ``module:Class`` (registered on the way;
    LawError with the reason if it cannot be)."""
    cls = LAWS.get(spec) or _BY_SPEC.get(spec)
    if cls is not None:
        return cls
    try:
        cls = import_class(spec, ControlLaw, LAWS, "fedgrid.plant.laws.ControlLaw")
    except ValueError as exc:
        raise LawError(str(exc)) from None
    if LAWS.get(getattr(cls, "name", None)) is cls:  # a registered law by its module:Class
        _BY_SPEC[spec] = cls
        return cls
    _register(spec, cls)
    return cls


def _register(spec: str, cls: type[ControlLaw]) -> None:
    problems = []
    if not isinstance(getattr(cls, "name", None), str) or not cls.name or ":" in cls.name:
        problems.append("a name without ':'")
    elif cls.name in LAWS and LAWS[cls.name] is not cls:
        problems.append(f"a name no other law has ({cls.name!r} is {LAWS[cls.name].__module__}'s)")
    code = getattr(cls, "code", None)
    if not isinstance(code, int) or code not in USER_CODES:
        problems.append(f"a code in {USER_CODES.start}..{USER_CODES.stop - 1}")
    elif code in _NAMES_BY_CODE and _NAMES_BY_CODE[code] != cls.name:
        problems.append(f"a code no other law has ({code} is {_NAMES_BY_CODE[code]!r}'s)")
    if getattr(cls, "computed_by", None) not in ("agent", "center", "nowhere"):
        problems.append("computed_by agent, center or nowhere")
    elif cls.on_reference and (cls.needs_model or cls.computed_by == "agent" and cls.local is ControlLaw.local):
        problems.append("on_reference only for a law the plant can compute (no model, a local set-point)")
    if problems:
        raise LawError(f"a law with {'; '.join(problems)}")
    LAWS[cls.name] = _BY_SPEC[spec] = cls
    _NAMES_BY_CODE[code] = cls.name
    SOURCE_CODE[cls.name] = code
    _COLOURS[code] = cls.colour


def source_name(code: int) -> str:
    """The name of a ``trajectory.source`` code (``code <n>`` for a law not known here)."""
    return _NAMES_BY_CODE.get(int(code), f"code {int(code)}")


def source_colour(code: int) -> str:
    return _COLOURS.get(int(code), "#8172b2")



TABLE_HEADER = ("| law | code | computed by | needs a model | on the reference | a fallback | what |",
                "| --- | --- | --- | --- | --- | --- | --- |")


def table(names=None) -> list[str]:
    """The laws' table as Markdown lines (the README's; ``names``: which, default every law
    known here, in the registry's order)."""
    def yes(flag: bool) -> str:
        return "yes" if flag else "no"
    rows = [LAWS[n] for n in (LAWS if names is None else names)]
    return [*TABLE_HEADER, *(f"| `{c.name}` | {c.code} | {c.computed_by} | {yes(c.needs_model)} | {yes(c.on_reference)} "
                             f"| {yes(c.fallback)} | {c.summary} |" for c in rows)]
