"""PSS/E power-flow data (``.raw``, versions 32 and 33) in MATPOWER's layout.

Read: the case identification line (IC, SBASE in MVA, REV, BASFRQ in Hz), buses, loads,
fixed shunts, generators, non-transformer branches, two- and three-winding transformers and
switched shunts; the sections between transformers and switched shunts (areas, dc lines,
impedance correction tables, multi-section lines, zones, owners, FACTS) are skipped, and so
is everything after the switched shunts. ``Q`` ends the data early (the remaining sections
are empty). Version 34 and later (system-wide data, switching devices, twelve ratings per
branch) and version 31 and earlier are refused.

How PSS/E's data become MATPOWER's (all powers MW / Mvar, impedances pu on SBASE):

- bus: I, IDE (1 PQ, 2 PV, 3 slack, 4 isolated), BASKV kV, AREA, ZONE, VM pu, VA deg,
  NVHI/NVLO (v33; 1.1/0.9 otherwise) -> bus_i, type, baseKV, area, zone, Vm, Va, Vmax, Vmin.
- load (STATUS 1): PL + j QL constant power -> Pd + j Qd; IP + j IQ constant current (MW and
  Mvar at 1 pu, IQ > 0 inductive) added to Pd + j Qd as at 1 pu (a warning when nonzero: at
  V != 1 pu PSS/E's load differs); YP + j YQ constant admittance (MW and Mvar at 1 pu, YQ < 0
  inductive) -> Gs += YP, Bs += YQ (exact: Gs is consumed and Bs injected at 1 pu).
- fixed shunt (STATUS 1): Gs += GL, Bs += BL.
- switched shunt (STAT 1): Bs += BINIT (field 10 in v32 and v33), the solved setting; its
  voltage control is not modelled (a warning when MODSW != 0).
- generator: PG, QG, QT, QB, VS, MBASE, PT, PB -> Pg, Qg, Qmax, Qmin, Vg, mBase, Pmax, Pmin;
  STAT; ZX of ZSORCE (pu on MBASE), GENCLS's x'_d. Remote regulation (IREG) is not modelled:
  the machine holds its own terminal at VS (a warning). ZR, RT, XT, GTAP are not used.
- branch (ST 1): R, X, B (total charging), RATEA..C; J < 0 (metered end) -> |J|. The line
  shunts GI, BI, GJ, BJ (pu) go into the end buses' Gs, Bs (a warning when nonzero).
- two-winding transformer (STAT 1), PSS/E's model bus I -- t1:1 -- Z -- 1:t2 -- bus J with
  t1, t2 in pu of the bus base voltages: CW 1 t = WINDV; CW 2 t = WINDV / BASKV (WINDV in kV);
  CW 3 t = WINDV * NOMV / BASKV (NOMV 0: BASKV). CZ 1 Z = R1-2 + j X1-2 on SBASE; CZ 2 Z on
  SBASE1-2 and NOMV1: Z * (SBASE / SBASE1-2) * (NOMV1 / BASKV_I)^2; CZ 3 R1-2 the load loss
  in W, X1-2 = |Z| on SBASE1-2: R = loss / 1e6 / SBASE1-2, X = sqrt(|Z|^2 - R^2), then as CZ 2.
  MATPOWER's branch (tap on the from side, fbus = I): ratio = t1 / t2, angle = ANG1 deg,
  r + j x = Z * t2^2 (PSS/E's Program Application Guide, eq. 4.21b; exact also for t2 != 1).
  The magnetizing admittance (CM 1: MAG1 + j MAG2 pu on SBASE; CM 2: MAG1 the no-load loss in
  W and MAG2 the exciting current in pu on SBASE1-2 and NOMV1, B inductive) goes into bus I's
  Gs, Bs (PSS/E places it at the winding-1 bus; it then stays when the transformer trips).
  The tap and phase controls (COD1 > 0) and impedance correction tables (TAB1) are not
  modelled: the stored WINDV1 / ANG1 are held (a warning).
- three-winding transformer: the star equivalent. A new bus (number 10^k + 1, 10^k + 2, ...
  above the largest, type 1, Vm, Va = VMSTAR, ANSTAR, baseKV 1) and one branch per winding
  from its bus to the star bus: Z1 = (Z12 + Z31 - Z23) / 2, Z2 = (Z12 + Z23 - Z31) / 2,
  Z3 = (Z23 + Z31 - Z12) / 2 (each pair's Z converted to SBASE as above, pair 1-2 on NOMV1,
  2-3 on NOMV2, 3-1 on NOMV3), ratio t_i (CW as above), angle ANG_i. STAT 0 all windings out,
  2 / 3 / 4 winding 2 / 3 / 1 out; MAG as for two windings, at the winding-1 bus.

Every problem is a CaseError naming the file, the line and the record.
"""

from __future__ import annotations

import math

from fedgrid.plant.importers.parsed import GEN_COLUMNS, PowerFlowData, SourceBranch, SourceBus, SourceGenerator
from fedgrid.plant.importers.records import Record, split_fields
from fedgrid.plant.network import CaseError

VERSIONS = (32, 33)
# v32 and v33 order their sections alike; the reader stops after the switched shunts
SECTIONS = ("bus", "load", "fixed shunt", "generator", "branch", "transformer", "area", "two-terminal dc line",
            "VSC dc line", "impedance correction table", "multi-terminal dc line", "multi-section line", "zone",
            "inter-area transfer", "owner", "FACTS device", "switched shunt")


class _Lines:
    """The file's lines and a cursor over its records."""

    def __init__(self, text: str, name: str):
        self.lines = text.splitlines()
        self.name = name
        self.pos = 0
        self.quit = False  # a "Q" line was read: no more data

    def at(self, line_no: int, section: str) -> str:
        return f"{self.name}:{line_no} ({section} data)"

    def record(self, section: str) -> Record | None:
        """The next record of ``section``; None at its end (a record starting with 0, or Q)."""
        if self.quit:
            return None
        while self.pos < len(self.lines):
            line = self.lines[self.pos]
            self.pos += 1
            if not line.strip() or line.lstrip().startswith("@!"):
                continue
            if line.strip().upper() == "Q":
                self.quit = True
                return None
            fields, _ = split_fields(line)
            if not fields:  # only a comment
                continue
            if fields[0] is not None and fields[0].strip() in ("0", "0.0"):
                return None
            return Record(tuple(fields), self.at(self.pos, section))
        raise CaseError(f"{self.name}: the file ends inside the {section} data (no record 0 ends it, no Q)")

    def continuation(self, section: str, first: Record) -> Record:
        """The next line of a multi-line record that began with ``first``."""
        while self.pos < len(self.lines):
            line = self.lines[self.pos]
            self.pos += 1
            if line.lstrip().startswith("@!"):
                continue
            fields, _ = split_fields(line)
            return Record(tuple(fields), self.at(self.pos, section))
        raise CaseError(f"{first.where}: the file ends inside this record")


def _header(lines: _Lines) -> tuple[float, int, float, str]:
    """(SBASE, REV, BASFRQ, title) from the case identification line and the two titles."""
    while lines.pos < len(lines.lines) and (not lines.lines[lines.pos].strip()
                                             or lines.lines[lines.pos].lstrip().startswith("@!")):
        lines.pos += 1
    if lines.pos >= len(lines.lines):
        raise CaseError(f"{lines.name}: empty (no case identification line)")
    fields, _ = split_fields(lines.lines[lines.pos])
    lines.pos += 1
    rec = Record(tuple(fields), f"{lines.name}:{lines.pos} (case identification)")
    ic = rec.integer(0, "IC", 0)
    if ic != 0:
        raise CaseError(f"{rec.where}: IC = {ic} marks a change case; a base case (IC = 0) is needed")
    sbase = rec.number(1, "SBASE", 100.0)
    if sbase <= 0:
        raise CaseError(f"{rec.where}: SBASE must be positive, not {sbase:g}")
    if len(rec) < 3 or rec.text(2) == "":
        raise CaseError(f"{rec.where}: no REV (the PSS/E version); versions {', '.join(map(str, VERSIONS))} are read")
    rev = rec.integer(2, "REV")
    if rev not in VERSIONS:
        raise CaseError(f"{rec.where}: PSS/E version {rev} is not read (versions {', '.join(map(str, VERSIONS))})")
    freq = rec.number(5, "BASFRQ", 60.0)
    titles = [lines.lines[i].strip() for i in (lines.pos, lines.pos + 1) if i < len(lines.lines)]
    lines.pos += 2
    return sbase, rev, freq, " / ".join(t for t in titles if t)


def _ratio(cw: int, windv: float, nomv: float, baskv: float, where: str, winding: int) -> float:
    """A winding's off-nominal ratio in pu of its bus base voltage (CW codes 1, 2, 3)."""
    if cw == 1:
        return windv
    if baskv <= 0:
        raise CaseError(f"{where}: CW = {cw} needs the base voltage of winding {winding}'s bus (BASKV is {baskv:g})")
    if cw == 2:
        return windv / baskv
    return windv * (nomv if nomv != 0 else baskv) / baskv


def _impedance(cz: int, r: float, x: float, sbase_w: float, nomv: float, baskv: float, sbase: float,
               where: str, pair: str) -> complex:
    """A winding pair's impedance in pu on the system base (CZ codes 1, 2, 3)."""
    if cz == 1:
        return complex(r, x)
    if sbase_w <= 0:
        raise CaseError(f"{where}: CZ = {cz} needs SBASE{pair} > 0, not {sbase_w:g}")
    if cz == 3:
        r = r / 1e6 / sbase_w
        if abs(x) < r:
            raise CaseError(f"{where}: CZ = 3 with |Z{pair}| = {x:g} pu below its R = {r:g} pu (from the load loss)")
        x = math.copysign(math.sqrt(x * x - r * r), x)
    factor = sbase / sbase_w
    if nomv != 0:
        if baskv <= 0:
            raise CaseError(f"{where}: CZ = {cz} with NOMV needs the winding bus's BASKV, not {baskv:g}")
        factor *= (nomv / baskv) ** 2
    return complex(r, x) * factor


def read_raw(text: str, name: str = "case.raw") -> PowerFlowData:
    """The power-flow data of a PSS/E ``.raw`` file's ``text`` (``name`` for messages)."""
    lines = _Lines(text, name)
    sbase, rev, freq, title = _header(lines)
    warnings: list[str] = []
    buses: dict[int, list[float]] = {}
    bus_where: dict[int, str] = {}
    bus_kv: dict[int, float] = {}

    def bus_of(rec: Record, i: int, what: str) -> int:
        n = abs(rec.integer(i, what))
        if n not in buses:
            raise CaseError(f"{rec.where}: {what} = {n} is not a bus of the bus data")
        return n

    # buses
    while (rec := lines.record("bus")) is not None:
        n = rec.integer(0, "I")
        if not 0 < n <= 999997:
            raise CaseError(f"{rec.where}: bus number {n} outside 1..999997")
        if n in buses:
            raise CaseError(f"{rec.where}: bus {n} defined twice")
        ide = rec.integer(3, "IDE", 1)
        if ide not in (1, 2, 3, 4):
            raise CaseError(f"{rec.where}: bus {n} has IDE = {ide} (1, 2, 3 or 4 expected)")
        kv = rec.number(2, "BASKV", 0.0)
        buses[n] = [n, ide, 0.0, 0.0, 0.0, 0.0, rec.integer(4, "AREA", 1), rec.number(7, "VM", 1.0),
                    rec.number(8, "VA", 0.0), kv, rec.integer(5, "ZONE", 1), rec.number(9, "NVHI", 1.1),
                    rec.number(10, "NVLO", 0.9)]
        bus_where[n] = rec.where
        bus_kv[n] = kv
    if not buses:
        raise CaseError(f"{name}: no bus data")

    # loads
    current = [0, 0.0, 0.0]
    while (rec := lines.record("load")) is not None:
        n = bus_of(rec, 0, "I")
        if rec.integer(2, "STATUS", 1) == 0:
            continue
        pl, ql = rec.number(5, "PL", 0.0), rec.number(6, "QL", 0.0)
        ip, iq = rec.number(7, "IP", 0.0), rec.number(8, "IQ", 0.0)
        yp, yq = rec.number(9, "YP", 0.0), rec.number(10, "YQ", 0.0)
        b = buses[n]
        b[2] += pl + ip
        b[3] += ql + iq
        b[4] += yp
        b[5] += yq
        if ip or iq:
            current = [current[0] + 1, current[1] + ip, current[2] + iq]
    if current[0]:
        warnings.append(f"{name}: {current[0]} loads have constant-current parts (IP {current[1]:g} MW, IQ "
                        f"{current[2]:g} Mvar in all): added to the constant-power load as at 1 pu")

    # fixed shunts
    while (rec := lines.record("fixed shunt")) is not None:
        n = bus_of(rec, 0, "I")
        if rec.integer(2, "STATUS", 1) != 0:
            buses[n][4] += rec.number(3, "GL", 0.0)
            buses[n][5] += rec.number(4, "BL", 0.0)

    # generators
    gens: list[SourceGenerator] = []
    remote, unused_z = [], 0
    while (rec := lines.record("generator")) is not None:
        n = bus_of(rec, 0, "I")
        gid = rec.text(1, "1").upper() or "1"
        mbase = rec.number(8, "MBASE", sbase)
        row = [0.0] * len(GEN_COLUMNS)
        row[:10] = [n, rec.number(2, "PG", 0.0), rec.number(3, "QG", 0.0), rec.number(4, "QT", 9999.0),
                    rec.number(5, "QB", -9999.0), rec.number(6, "VS", 1.0), mbase, 1,
                    rec.number(16, "PT", 9999.0), rec.number(17, "PB", -9999.0)]
        status = rec.integer(14, "STAT", 1)
        ireg = rec.integer(7, "IREG", 0)
        if status and ireg not in (0, n):
            remote.append(f"{n}->{ireg}")
        if status and (rec.number(9, "ZR", 0.0) or rec.number(11, "RT", 0.0) or rec.number(12, "XT", 0.0)):
            unused_z += 1
        gens.append(SourceGenerator(bus=n, id=gid, row=tuple(row), in_service=status != 0, mbase=mbase,
                                    zsorce_x=rec.number(10, "ZX", 1.0), where=rec.where))
    if remote:
        warnings.append(f"{name}: generators regulating a remote bus (IREG: {', '.join(remote[:8])}"
                        f"{', ...' if len(remote) > 8 else ''}) hold their own terminal at VS here")
    if unused_z:
        warnings.append(f"{name}: {unused_z} generators have ZR, RT or XT: not used (the classical machine has "
                        f"x'_d only; step-up transformers must be branches)")

    branches: list[SourceBranch] = []
    line_shunts = 0

    # non-transformer branches
    while (rec := lines.record("branch")) is not None:
        i, j = bus_of(rec, 0, "I"), bus_of(rec, 1, "J")
        r, x = rec.number(3, "R", 0.0), rec.number(4, "X")
        if r == 0 and x == 0:
            raise CaseError(f"{rec.where}: branch {i}-{j} has zero impedance (bus ties are not modelled)")
        on = rec.integer(13, "ST", 1) != 0
        if on:
            gi, bi, gj, bj = (rec.number(k, nm, 0.0) for k, nm in ((9, "GI"), (10, "BI"), (11, "GJ"), (12, "BJ")))
            if gi or bi or gj or bj:
                line_shunts += 1
                buses[i][4] += gi * sbase
                buses[i][5] += bi * sbase
                buses[j][4] += gj * sbase
                buses[j][5] += bj * sbase
        branches.append(SourceBranch(
            row=(i, j, r, x, rec.number(5, "B", 0.0), rec.number(6, "RATEA", 0.0), rec.number(7, "RATEB", 0.0),
                 rec.number(8, "RATEC", 0.0), 0.0, 0.0, 1 if on else 0, -360.0, 360.0),
            ckt=rec.text(2, "1"), where=rec.where))
    if line_shunts:
        warnings.append(f"{name}: {line_shunts} branches have line shunts (GI, BI, GJ, BJ): added to their end "
                        f"buses' shunts (they then stay when the branch trips)")

    # transformers
    controlled, corrected, magnetized, star = 0, 0, 0, []
    star_base = 10 ** math.ceil(math.log10(max(buses) + 1))
    while (rec := lines.record("transformer")) is not None:
        i, j = bus_of(rec, 0, "I"), bus_of(rec, 1, "J")
        k = abs(rec.integer(2, "K", 0))
        if k:
            k = bus_of(rec, 2, "K")
        cw, cz, cm = rec.integer(4, "CW", 1), rec.integer(5, "CZ", 1), rec.integer(6, "CM", 1)
        for code, value, allowed in (("CW", cw, (1, 2, 3)), ("CZ", cz, (1, 2, 3)), ("CM", cm, (1, 2))):
            if value not in allowed:
                raise CaseError(f"{rec.where}: transformer {i}-{j}{f'-{k}' if k else ''} has {code} = {value}")
        stat = rec.integer(11, "STAT", 1)
        ckt = rec.text(3, "1")
        line2 = lines.continuation("transformer", rec)
        windings = [lines.continuation("transformer", rec) for _ in range(3 if k else 2)]
        ends = (i, j, k) if k else (i, j)
        kv = [bus_kv[b] for b in ends]
        ratios, angles, rates, nomv = [], [], [], []
        for w, wrec in enumerate(windings):
            default = kv[w] if cw == 2 else 1.0
            windv = wrec.number(0, f"WINDV{w + 1}", default) or default
            nomv.append(wrec.number(1, f"NOMV{w + 1}", 0.0))
            ratios.append(_ratio(cw, windv, nomv[w], kv[w], wrec.where, w + 1))
            if ratios[-1] <= 0:
                raise CaseError(f"{wrec.where}: winding {w + 1} ratio {ratios[-1]:g} is not positive")
            if k or w == 0:  # a two-winding transformer's line 4 holds WINDV2, NOMV2 only
                angles.append(wrec.number(2, f"ANG{w + 1}", 0.0))
                rates.append(tuple(wrec.number(c, f"RAT{'ABC'[c - 3]}{w + 1}", 0.0) for c in (3, 4, 5)))
                corrected += wrec.integer(13, f"TAB{w + 1}", 0) != 0 and stat != 0
                controlled += wrec.integer(6, f"COD{w + 1}", 0) > 0 and stat != 0
        if k:
            on = (stat not in (0, 4), stat not in (0, 2), stat not in (0, 3))
            if stat not in (0, 1, 2, 3, 4):
                raise CaseError(f"{rec.where}: three-winding transformer {i}-{j}-{k} has STAT = {stat}")
        else:
            if stat not in (0, 1):
                raise CaseError(f"{rec.where}: two-winding transformer {i}-{j} has STAT = {stat} (0 or 1)")
            on = (stat == 1,)
        # magnetizing admittance at the winding-1 bus, in MW / Mvar at 1 pu
        mag1, mag2 = rec.number(7, "MAG1", 0.0), rec.number(8, "MAG2", 0.0)
        if (mag1 or mag2) and on[0]:
            magnetized += 1
            if cm == 1:
                g, b = mag1, mag2
            else:
                sbase12 = line2.number(2, "SBASE1-2", sbase)
                v_ratio = (kv[0] / nomv[0]) ** 2 if nomv[0] and kv[0] > 0 else 1.0
                g = mag1 / 1e6 / sbase * v_ratio
                y = abs(mag2) * sbase12 / sbase * v_ratio
                if y < g:
                    raise CaseError(f"{rec.where}: CM = 2 with exciting current {mag2:g} pu below its no-load loss")
                b = -math.sqrt(y * y - g * g)
            buses[i][4] += g * sbase
            buses[i][5] += b * sbase
        if not k:
            z = _impedance(cz, line2.number(0, "R1-2", 0.0), line2.number(1, "X1-2"),
                           line2.number(2, "SBASE1-2", sbase), nomv[0], kv[0], sbase, line2.where, "1-2")
            z *= ratios[1] ** 2
            if z == 0:
                raise CaseError(f"{line2.where}: transformer {i}-{j} has zero impedance")
            branches.append(SourceBranch(
                row=(i, j, z.real, z.imag, 0.0, *rates[0], ratios[0] / ratios[1], angles[0], 1 if on[0] else 0,
                     -360.0, 360.0),
                ckt=ckt, where=rec.where))
            continue
        zs = [_impedance(cz, line2.number(3 * p, f"R{a}-{b}", 0.0), line2.number(3 * p + 1, f"X{a}-{b}"),
                         line2.number(3 * p + 2, f"SBASE{a}-{b}", sbase), nomv[p], kv[p], sbase, line2.where,
                         f"{a}-{b}")
              for p, (a, b) in enumerate(((1, 2), (2, 3), (3, 1)))]
        z12, z23, z31 = zs
        legs = ((z12 + z31 - z23) / 2, (z12 + z23 - z31) / 2, (z23 + z31 - z12) / 2)
        if stat == 0:
            continue  # the star bus would be alone
        s = star_base + len(star) + 1
        star.append(s)
        buses[s] = [s, 1, 0.0, 0.0, 0.0, 0.0, buses[i][6], line2.number(9, "VMSTAR", 1.0),
                    line2.number(10, "ANSTAR", 0.0), 1.0, buses[i][10], 1.1, 0.9]
        bus_where[s] = f"{rec.where}: star bus of transformer {i}-{j}-{k}"
        for w in range(3):
            if legs[w] == 0:
                raise CaseError(f"{line2.where}: transformer {i}-{j}-{k}: winding {w + 1}'s star impedance is zero")
            branches.append(SourceBranch(
                row=(ends[w], s, legs[w].real, legs[w].imag, 0.0, *rates[w], ratios[w], angles[w],
                     1 if on[w] else 0, -360.0, 360.0),
                ckt=ckt, where=f"{rec.where} (winding {w + 1})"))
    if star:
        warnings.append(f"{name}: three-winding transformers as star equivalents with star buses "
                        f"{star[0]}..{star[-1]}")
    if magnetized:
        warnings.append(f"{name}: {magnetized} transformers have a magnetizing admittance: added to their "
                        f"winding-1 bus's shunt")
    if controlled:
        warnings.append(f"{name}: {controlled} transformers have automatic tap or phase control (COD > 0): held at "
                        f"the stored ratio and angle")
    if corrected:
        warnings.append(f"{name}: {corrected} transformers name an impedance correction table (TAB): not applied")

    # sections up to the switched shunts: skipped
    for section in SECTIONS[SECTIONS.index("transformer") + 1: -1]:
        while lines.record(section) is not None:
            pass
    switched = 0
    while (rec := lines.record("switched shunt")) is not None:
        n = bus_of(rec, 0, "I")
        if rec.integer(3, "STAT", 1) != 0:
            buses[n][5] += rec.number(9, "BINIT", 0.0)
            switched += rec.integer(1, "MODSW", 1) != 0
    if switched:
        warnings.append(f"{name}: {switched} switched shunts with voltage control (MODSW != 0): held at BINIT")

    rules = (f"PSS/E RAW version {rev}: loads' IP/IQ added to Pd/Qd at 1 pu, YP/YQ to Gs/Bs; fixed shunts GL/BL and "
             f"switched shunts' BINIT to Gs/Bs; transformer ratio t1/t2 on the from (winding 1) side, ANG1 its shift, "
             f"Z on SBASE times t2^2; MAG at the winding-1 bus",)
    return PowerFlowData(
        source=name, format=f"PSS/E RAW version {rev}", base_mva=sbase, frequency_hz=freq, title=title,
        buses=tuple(SourceBus(tuple(row), bus_where[n]) for n, row in buses.items()),
        generators=tuple(gens), branches=tuple(branches), warnings=tuple(warnings), rules=rules)
