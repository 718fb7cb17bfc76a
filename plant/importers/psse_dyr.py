"""PSS/E dynamic data (``.dyr``): the synchronous machines, reduced to the classical model.

A ``.dyr`` is free format: each record is ``BUS 'MODEL' ID con1 con2 ... /``, may span lines
and ends with an unquoted ``/``. Read (constants in PSS/E's order, H in s and reactances in
pu, all on the machine base MBASE of the generator's power-flow record):

- ``GENCLS``: H, D. Its x'_d is not in the record: as in PSS/E it is the generator's ZSORCE
  reactance ZX from the ``.raw`` (MBASE base).
- ``GENROU``, ``GENROE`` (round rotor): T'do, T''do, T'qo, T''qo, H, D, Xd, Xq, X'd, X'q,
  X''d, Xl, S(1.0), S(1.2): H and X'd are kept.
- ``GENSAL``, ``GENSAE`` (salient pole): T'do, T''do, T''qo, H, D, Xd, Xq, X'd, X''d, Xl,
  S(1.0), S(1.2): H and X'd are kept.

The reduction to the classical model: the machine is a constant EMF E' behind x'_d (the
d-axis transient reactance) with the swing equation of its rotor (inertia H); saliency
(Xq, X'q), the subtransient and transient time constants, saturation and the exciter,
governor and stabilizer dynamics are ignored: E' stays at its pre-fault value, the
mechanical power at its pre-fault value. Damping D is kept in the records but not used.

Every other model (exciters such as EXDC2 or ESST3A, governors such as TGOV1, stabilizers,
user models, ANDES's extensions such as ``Line 'Toggle' ...``) is ignored, with one warning
line per model name giving its number of records. A malformed machine record, or a file
whose last record has no ``/``, is a CaseError naming the file and the line.
"""

from __future__ import annotations

from fedgrid.plant.importers.parsed import MachineRecord
from fedgrid.plant.importers.records import Record, split_fields
from fedgrid.plant.network import CaseError

# model -> (number of constants, index of H, index of D, index of X'd or None)
MACHINE_MODELS = {
    "GENCLS": (2, 0, 1, None),
    "GENROU": (14, 4, 5, 8),
    "GENROE": (14, 4, 5, 8),
    "GENSAL": (12, 3, 4, 7),
    "GENSAE": (12, 3, 4, 7),
}


def _records(text: str, name: str):
    """(fields, first line number) of every record of a ``.dyr``."""
    fields: list = []
    start = 0
    for no, line in enumerate(text.splitlines(), 1):
        got, ended = split_fields(line)
        if got and not fields:
            start = no
        fields.extend(got)
        if ended:
            if fields:
                yield fields, start
            fields = []
    if fields:
        raise CaseError(f"{name}:{start}: the record starting here has no '/' ending it")


def read_dyr(text: str, name: str = "case.dyr") -> tuple[list[MachineRecord], list[str]]:
    """The machine records of a ``.dyr`` file's ``text`` and the warnings (one line each)."""
    machines: list[MachineRecord] = []
    ignored: dict[str, int] = {}
    for fields, line in _records(text, name):
        where = f"{name}:{line}"
        if len(fields) < 2 or fields[1] is None or not fields[1].strip():
            raise CaseError(f"{where}: not a record BUS 'MODEL' ID ... /")
        model = fields[1].strip().upper()
        if model not in MACHINE_MODELS:
            shown = next((m for m in ignored if m.upper() == model), fields[1].strip())
            ignored[shown] = ignored.get(shown, 0) + 1
            continue
        where = f"{where} ({model})"
        rec = Record(tuple(fields), where)
        bus = rec.integer(0, "BUS")
        if bus <= 0:
            raise CaseError(f"{where}: bus number {bus} is not positive")
        count, ih, idamp, ix = MACHINE_MODELS[model]
        cons = [rec.number(3 + c, f"constant {c + 1} of {count}") for c in range(count)]
        h = cons[ih]
        if h <= 0:
            raise CaseError(f"{where}: H = {h:g} s; a machine needs H > 0 (PSS/E's H = 0 infinite bus is not modelled)")
        xd1 = None if ix is None else cons[ix]
        if xd1 is not None and xd1 <= 0:
            raise CaseError(f"{where}: X'd = {xd1:g} pu is not positive")
        machines.append(MachineRecord(bus=bus, id=rec.text(2, "1").upper() or "1", model=model, h_s=h,
                                      damping=cons[idamp], xd_prime=xd1, where=where))
    warnings = [f"{name}: {n} {model} record{'s' if n > 1 else ''} ignored (not a synchronous-machine model)"
                for model, n in ignored.items()]
    return machines, warnings
