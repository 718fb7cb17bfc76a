"""Everything that reads the case, on the shipped cases of many and of few machines: NPCC (46
machines, 140 buses, the reference G25, the machine of largest H) and Kundur (4). ``testbed
run`` in process under CPFL and DPFL (summary, ``metrics.json``, ``report.md``, figures that
can be read at 46 machines), the wire and the telemetry of 46 generators, the monitor's view
at 46 generators in a 140x60 and an 80x24 console, ``testbed topology npcc``, an experiment
over Kundur's faults, the access control for 45 agents and chaos's victims."""

import json
import math
import re

import numpy as np
import pytest
import yaml
from rich.console import Console

from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.access import Secrets, grants
from fedgrid.testbed.contracts.scenario import load_scenario, parse_scenario
from fedgrid.testbed.runs.run_metrics import generator_runs
from fedgrid.testbed.shells.inprocess import run_phase
from fedgrid.testbed.tools.chaos.plan import ChaosError, victims_by_phase
from fedgrid.testbed.tools.cli import main
from fedgrid.testbed.tools.experiment import experiment_tables, load_experiment, row_of
from fedgrid.testbed.tools.experiment.figures import SYNC_FIGURE, same_runs_collapsed, write_figures
from fedgrid.testbed.tools.monitor import MonitorState, render
from fedgrid.testbed.tools.report import (
    FEW_GENERATORS,
    FIGURE_PX,
    HIGHLIGHTED,
    figure_height_px,
    link_order,
    link_rows,
    most_changed,
)
from tests.support import png_size, write_scenario

NPCC_AGENTS = tuple(f"G{i}" for i in range(1, 47) if i != 25)
T0 = 1_700_000_000.0  # a wall clock for the monitor's updates


def npcc(**extra) -> dict:
    return {"name": "npcc", "plant": {"horizon": 1.0}, "grid": {"case": "npcc", "fault": "F1"}, **extra}


# --- names ------------------------------------------------------------------------------------


def test_generator_runs_name_the_agents_around_the_reference():
    gens = tuple(f"G{i}" for i in range(1, 47))
    assert generator_runs(NPCC_AGENTS, gens) == "G1..G24, G26..G46"
    assert generator_runs([f"G{i}" for i in range(2, 11)]) == "G2..G10"  # as span on IEEE 39
    assert generator_runs(["G1", "G3", "G4", "G5"], ("G1", "G2", "G3", "G4", "G5")) == "G1, G3..G5"  # IEEE 14, G2 ref
    assert generator_runs(["G10", "G2", "G3"], gens) == "G2..G3, G10"  # in the case's order, not the text's
    assert generator_runs(["G7"], gens) == "G7" and generator_runs([], gens) == ""
    sc = parse_scenario(npcc(deployment={"default": "dpfl"}))
    assert sc.reference == "G25" and sc.agents == NPCC_AGENTS and len(sc.generators) == 46


# --- testbed run, metrics, report and figures -------------------------------------------------


@pytest.mark.parametrize("mode", ["cpfl", "dpfl"])
def test_testbed_run_on_npcc_prints_writes_and_draws_46_machines(mode, tmp_path, capsys):
    f = write_scenario(tmp_path / "npcc.yaml", npcc(deployment={"default": mode}))
    out = tmp_path / "run"
    assert main(["run", str(f), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert len(re.findall(r"^│\s+G\d+ │", printed, re.MULTILINE)) == 46  # the summary: a row per generator
    assert "pole slips against G25" in printed
    m = json.loads((out / "metrics.json").read_text())
    assert list(m["generators"]) == [f"G{i}" for i in range(1, 47)]
    assert m["units"]["ess_energy_pu_s"].endswith("(system: sum over G1..G24, G26..G46)")
    assert m["control_steps"]["G46"] == {mode: 26} and m["control_steps"]["G25"] == {"cpfl": 26}  # the reference: CPFL
    md = (out / "report.md").read_text()
    assert "Average stability time over G1..G24, G26..G46:" in md and "Energy over G1..G24, G26..G46:" in md
    assert md.count(f"| {mode} |") == 45 + (mode == "cpfl") and "| G25 | cpfl |" in md
    for name in ("omega", "delta", "p_u", "sources"):
        png = out / "figures" / f"{name}.png"
        assert png_size(png) == (FIGURE_PX[0], figure_height_px(46)), name
        assert png.stat().st_size > 20_000, name  # drawn


def test_the_figures_of_few_machines_keep_their_size_and_many_get_room():
    assert FEW_GENERATORS >= 10  # IEEE 39's figures (10 machines) are drawn as they always were
    assert figure_height_px(4) == figure_height_px(10) == FIGURE_PX[1]
    assert figure_height_px(46) == FIGURE_PX[1] + 36 * (figure_height_px(11) - FIGURE_PX[1]) > FIGURE_PX[1]


def test_the_highlighted_machines_are_those_of_largest_change():
    t = np.arange(100)[:, None]
    y = np.zeros((100, 46)) + np.arange(46) * 0.1  # different starting values: not a change
    y[:, 40] += np.sin(t[:, 0] / 5)  # swings of 1, 2, ... on G41, G12, G3
    y[:, 11] += 2 * np.sin(t[:, 0] / 5)
    y[50:, 2] += 3.0
    y[60, 30] = np.nan  # a machine beyond the model's bounds counts as the most changed
    assert most_changed(y)[:4] == [30, 2, 11, 40] and len(most_changed(y)) == HIGHLIGHTED


def test_the_link_table_and_the_link_rows_follow_the_case():
    gens = [f"G{i}" for i in range(1, 47)]
    links = ["center->G10", "G10->center", "G2->center", "center->aggregator", "center->G2"]
    assert sorted(links, key=lambda k: link_order(k, gens)) == ["G2->center", "center->G2", "G10->center",
                                                                "center->G10", "center->aggregator"]
    assert link_rows("loss on G12<->center (p = 0.3)", gens) == [11]
    assert link_rows("link_down on G4*<->center", gens) == [3, *range(39, 46)]  # G4, G40..G46
    assert link_rows("loss on center->aggregator (p = 0.2)", gens) == []  # no generator's row: the whole height


# --- the wire and the telemetry of 46 generators ------------------------------------------------


def test_npcc_runs_through_the_wire_and_its_telemetry_fits_with_every_link_faulty():
    window = [0.6, 1.0]
    links = [{"kind": k, "link": "*<->center", "p": 0.2, "window": window} for k in ("loss", "duplicate", "reorder")]
    sc = parse_scenario(npcc(deployment={"default": "cpfl"},
                             network=[*links, {"kind": "latency", "link": "*<->center", "steps": 2, "window": window}]))
    roles, *_ = run_phase(sc, "execute", None, True)  # every message encoded and decoded, pdc and grid of 46 entries
    stats = {k: v for k, v in roles["plant"].stats().items() if isinstance(v, (int, float, str, bool))}  # as the shell
    stats.update({"pid": 1, "beat": 1, "received": 1, "sent": 1, "handler_errors": 0, "rejected_wire": 0,
                  "wall_time": T0, "started_wall": T0})  # and the node's counters (testbed/shells/node.py)
    stats.update({f"recv:act/{g}": 100 for g in NPCC_AGENTS} | {f"malformed:act/{g}": 1 for g in NPCC_AGENTS})
    assert len(stats) > 512  # the former cap: the plant's heartbeat would have been refused
    payload = wire.encode("telemetry", "plant", 1, None, None, {"role": "plant", "stats": stats})
    assert wire.decode(payload, frozenset({"telemetry"})).body["stats"] == stats
    worst = {f"link:{a}->{b}:{kind}:{o}": 30000 for i in range(1, 129)
             for a, b, kind in ((f"G{i}", "center", "pmu"), ("center", f"G{i}", "cmd"))
             for o in ("sent", "delivered", "late", "dropped", "duplicated")}
    worst |= {f"{k}:G{i}": 0.123456 for i in range(1, 129) for k in ("w", "dev", "pu", "recv:act/", "malformed:act/")}
    assert len(worst) <= wire.StatsField.MAX_ENTRIES  # 128 machines, every counter there
    payload = wire.encode("telemetry", "plant", 1, None, None, {"role": "plant", "stats": worst})
    assert len(payload) <= wire.MAX_BYTES["telemetry"] and wire.decode(payload, frozenset({"telemetry"}))


# --- the monitor --------------------------------------------------------------------------------


def npcc_view(phase: str = "execute") -> MonitorState:
    """A monitor's state of an NPCC run: G41 and G44 swing 20 times wider than the rest, G12's
    agent is gone, G7's link is down; ten events, one of them long."""
    gens = tuple(f"G{i}" for i in range(1, 47))
    st = MonitorState("npcc-run", generators=gens, reference="G25")
    st.on_event("phase", phase, None)
    st.on_alive("plant", True)
    for g in NPCC_AGENTS:
        st.on_alive(f"agent/{g}", g != "G12")
    for k in range(40):
        stats = {"state": "stepping", "t": 2 + k / 2, "horizon": 300.0, "wall_time": T0 + k / 2}
        for i, g in enumerate(gens):
            amp = 0.002 * (1 + i % 7) * (20 if g in ("G41", "G44") else 1)
            stats |= {f"w:{g}": amp * math.sin(k / 3 + i), f"dev:{g}": 0.01 * i, f"pu:{g}": -0.1 * amp,
                      f"src:{g}": "cpfl" if g == "G25" else "dpfl", f"wan:{g}": "down" if g == "G7" else "ok"}
        st.on_telemetry("plant", stats, at=T0 + k / 2)
    if phase == "train":
        st.on_telemetry("aggregator", {"phase": "train", "round": 3, "rounds": 20, "participants": 45, "last_loss": 2.5e-4,
                                       **{f"weight:{g}": (1 + (i % 5) / 10) / 54 for i, g in enumerate(NPCC_AGENTS)}},
                        at=T0 + 20)
    for j in range(10):
        st.on_event("trip", f"event {j}" + " with a long description" * (8 if j == 9 else 1), 1.0 + j)
    return st


def screen(state: MonitorState, width: int, height: int, **kw) -> list[str]:
    console = Console(width=width, height=height, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    console.print(render(state, T0 + 20, **kw))
    return console.export_text().splitlines()


def rows_of(lines: list[str]) -> list[str]:
    return [m.group(1) for line in lines if (m := re.match(r"(G\d+)\s+(DPFL|CPFL|offline)\s", line))]


def test_the_monitor_shows_every_generator_of_npcc_in_a_140x60_terminal():
    lines = screen(npcc_view(), 140, 60)
    assert len(lines) <= 60 and max(map(len, lines)) <= 140
    assert rows_of(lines) == [f"G{i}" for i in range(1, 47)]  # all of them, in the case's order
    assert "omega trend (±0.24 rad/s)" in lines[1] and "more" not in "\n".join(lines)
    assert re.search(r"^G12\s+offline\s", "\n".join(lines), re.MULTILINE)
    assert lines[-1] == "q or Ctrl-C: leave (the run goes on)" and "t =   10.00 s  trip: event 9" in "\n".join(lines)
    trained = screen(npcc_view("train"), 140, 60)  # the FL panel too: the events give way, not the rows
    assert len(trained) <= 60 and len(rows_of(trained)) == 46
    assert any(line.startswith("    weights, largest ") and line.endswith(" of 45: " + line.split(": ", 1)[1])
               for line in trained)


def test_the_monitor_shows_the_most_disturbed_of_npcc_in_an_80x24_terminal():
    lines = screen(npcc_view(), 80, 24)
    text = "\n".join(lines)
    assert len(lines) == 24 and max(map(len, lines)) <= 80
    shown = rows_of(lines)
    assert 10 <= len(shown) < 46 and shown == sorted(shown, key=lambda g: int(g[1:]))  # still in the case's order
    assert {"G7", "G12", "G41", "G44"} <= set(shown)  # the link down, the agent gone, the widest swings
    hidden = next(line for line in lines if line.startswith(f"+{46 - len(shown)} more within ±"))
    assert f"(rows: the {len(shown)} most disturbed): G1..G" in hidden
    assert "δ-δ* rad" in lines[2] and re.search(r"trend ±0\.24\s*$", lines[2])  # the narrow headers
    assert re.search(r"^G41 .*[▁▂▃▄▅▆▇█]{16,}$", text, re.MULTILINE)  # the latest samples that fit
    assert lines[-1] == "q or Ctrl-C: leave (the run goes on)" and "event 9" in text  # the events: the last
    assert all(len(line) <= 80 for line in screen(npcc_view("train"), 80, 24))
    assert len(screen(npcc_view("train"), 80, 24)) == 24
    under_bars = screen(npcc_view(), 80, 24, reserve=3)  # under testbed up's three progress bars
    assert len(under_bars) == 21 and under_bars[-1].startswith("q or Ctrl-C")


def test_a_monitor_attached_late_to_a_short_npcc_run_keeps_what_it_heard_and_leaves_at_its_end():
    """As seen attached to `testbed up` of NPCC over 2 s: the plant's telemetry and its end came
    before the orchestrator's telemetry said the phase; that phase learned later wiped the rows
    and the end was never taken as the run's, so the view stayed up, every agent `offline`."""
    st = npcc_view()
    st.phase = None  # as if attached before the orchestrator's first telemetry
    last = {**st.plant, "state": "done", "t": 2.0}
    st.on_telemetry("plant", last, at=T0 + 21)
    st.on_event("end", "horizon reached", 2.0, at=T0 + 21)
    for g in NPCC_AGENTS:
        st.on_alive(f"agent/{g}", False)
    assert st.ended_at is None
    st.on_telemetry("orchestrator", {"phase": "execute"}, at=T0 + 22)
    assert st.phase == "execute" and st.ended_at == T0 + 21  # the end: the monitor leaves
    assert st.plant == last and st.source("G41") == "DPFL"  # the rows kept, the last sources shown
    st.on_event("phase", "collect", None)  # a phase that follows another: the old rows go
    assert st.plant == {}


def test_the_monitor_of_ieee39_is_unchanged_where_it_fits():
    st = MonitorState("r", generators=tuple(f"G{i}" for i in range(1, 11)), reference="G1")
    st.on_event("phase", "train", None)
    st.on_telemetry("plant", {"state": "stepping", "t": 1.0, "horizon": 300.0, **{f"w:G{i}": 0.001 * i for i in range(1, 11)}},
                    at=T0)
    st.on_telemetry("aggregator", {"phase": "train", "round": 1, "rounds": 20,
                                   **{f"weight:G{i}": 0.111 for i in range(2, 11)}}, at=T0 + 19)
    lines = screen(st, 160, 60)
    assert lines[1].split() == ["gen", "control", "omega", "rad/s", "delta-delta*", "rad", "P_u", "pu", "link", "alive",
                                "omega", "trend", "(±0.01", "rad/s)"]
    assert rows_of(lines) == [] and len([x for x in lines if re.match(r"G\d+ ", x)]) == 10
    assert "    weights: G2 0.111 G3 0.111 G4 0.111 G5 0.111 G6 0.111 G7 0.111 G8 0.111 G9 0.111 G10 0.111" in lines


# --- testbed topology ---------------------------------------------------------------------------


def test_topology_of_npcc_gives_the_weight_zones_of_its_fault_library(capsys):
    assert main(["topology", "npcc", "--areas", "2"]) == 0
    out = capsys.readouterr().out
    assert "Weights over G1, G2, " in out and ", G24, G26, " in out and "(reference G25)" in out
    assert len(re.findall(r"^\| G\d+ \| [\d.]+ \| ", out, re.MULTILINE)) == 45  # a row per client
    assert "Weight by zone" in out and "| F1 | 25.4 / 28.7 / 45.9 | " in out  # IIWFedAvg's zones of F1 (bus 127)
    for fault in ("F1", "F2", "F3", "F4", "F5"):  # each of the library's faults, each strategy's zones summing to 100 %
        [row] = re.findall(rf"^\| {fault} \| (.*) \|$", out, re.MULTILINE)
        zones = [[float(x) for x in cell.split(" / ")] for cell in row.split(" | ")]
        assert len(zones) == 4 and all(sum(z) == pytest.approx(100.0, abs=0.15) for z in zones), row
    assert re.search(r"^\| 2 \| 0: G1, .*; 1: .* \| 0\.00, [\d.]+ \|$", out, re.MULTILINE)


# --- experiments --------------------------------------------------------------------------------


def test_an_experiment_over_two_faults_of_kundur(tmp_path, capsys):
    exp = {"experiment": "kundur", "seeds": 1,
           "base": {"name": "kundur", "plant": {"horizon": 1.0}, "grid": {"case": "kundur", "fault": "F1"},
                    "deployment": {"default": "dpfl"}},
           "variants": {"fault": {"F1": {}, "F2": {"grid": {"fault": "F2"}}}},
           "tables": [{"title": "Worst nadir (rad/s)", "rows": "fault", "columns": ["worst_nadir", "pole_slips"],
                       "value": "{col}"},
                      {"title": "Nadir per agent (rad/s)", "rows": ["G2", "G3", "G4"], "columns": "fault",
                       "value": "generators.{row}.nadir"}]}
    f = tmp_path / "kundur.yaml"
    f.write_text(yaml.safe_dump(exp))
    assert main(["experiment", str(f), "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    worst, per_agent = summary["tables"]
    assert worst["rows"] == ["F1", "F2"] and per_agent["rows"] == ["G2", "G3", "G4"]
    assert per_agent["rows_axis"] is None and per_agent["columns_axis"] == "fault"
    nadir = {g: [c["here"] for c in line] for g, line in zip(per_agent["rows"], per_agent["cells"])}
    metrics = json.loads((tmp_path / "out" / "kundur_F2_s0" / "metrics.json").read_text())
    assert nadir["G3"][1] == pytest.approx(metrics["generators"]["G3"]["nadir"])
    assert worst["cells"][1][0]["here"] == pytest.approx(max(metrics["generators"][g]["nadir"] for g in ("G2", "G3", "G4")))
    assert [r["status"] for r in summary["rows"]] == ["ok"] * 2
    assert (tmp_path / "out" / "figures" / SYNC_FIGURE).exists()


def test_experiment_tables_of_46_machines_stay_usable(tmp_path):
    """A table with a row per agent of NPCC: its synchrony grid is one row (every row holds the
    same runs), and a run's fallbacks name runs of neighbours."""
    exp_raw = {"experiment": "npcc", "seeds": 2, "base": npcc(deployment={"default": "dpfl"}),
               "variants": {"controller": {"DPFL": {}, "CPFL": {"deployment": {"default": "cpfl"}}}},
               "tables": [{"title": "nadir", "rows": list(NPCC_AGENTS), "columns": "controller",
                           "value": "generators.{row}.nadir"}]}
    f = tmp_path / "npcc.yaml"
    f.write_text(yaml.safe_dump(exp_raw, sort_keys=False))
    exp = load_experiment(f)
    gens = {g: {"nadir": 0.1 * i, "hops": 3} for i, g in enumerate(f"G{k}" for k in range(1, 47))}
    metrics = {name: {"generators": gens, "synchronous": True} for name in (sc.name for _, sc in exp.cells)}
    [table] = experiment_tables(exp, metrics)
    assert len(table["rows"]) == 45 and table["rows_axis"] is None
    assert table["cells"][44][0]["here"] == pytest.approx(0.1 * 45)  # G46
    one = same_runs_collapsed(table)
    assert one["rows"] == ["all 45 rows (the same runs)"] and len(one["cells"]) == 1 and one["columns"] == ["DPFL", "CPFL"]
    assert same_runs_collapsed({**table, "rows_axis": "generator"})["rows"] == table["rows"]  # an axis: as it is
    written = write_figures(tmp_path / "figs", [table])
    assert png_size(written[-1])[1] < 400  # the synchrony grid: one row, not 45
    sc = exp.cells[0][1]
    row = row_of(sc, {"generators": gens, "synchronous": True, "average_stability_time_s": math.inf,
                      "communication": {"fallbacks": {g: (5 if g != "G7" else 0) for g in NPCC_AGENTS}}}, "run", 1.0)
    assert row["fell_back"] == "G1..G6, G8..G24, G26..G46" and row["worst_nadir"] == pytest.approx(4.5)


# --- access, names, chaos ---------------------------------------------------------------------


def test_the_access_control_of_45_agents_binds_each_to_its_own_topics():
    g = grants(Secrets.new("r", NPCC_AGENTS, "G25"))
    assert "agent/G25" not in g and {f"agent/{a}" for a in NPCC_AGENTS} <= set(g)
    for agent in ("G1", "G4", "G46"):
        puts = g[f"agent/{agent}"][("put", "ingress")]
        own = {k for k in puts if k.startswith(("tb/r/act/", "tb/r/fl/update/", "tb/r/cmd/", "tb/r/pmu/"))}
        assert own == {f"tb/r/act/{agent}", f"tb/r/fl/update/{agent}"}  # G4's, not G40..G46's (exact keys)
        reads = g[f"agent/{agent}"][("declare_subscriber", "ingress")]
        assert {k for k in reads if k.startswith(("tb/r/pmu/", "tb/r/cmd/"))} == {f"tb/r/pmu/{agent}", f"tb/r/cmd/{agent}"}
    center = g["center"][("put", "ingress")]
    assert {f"tb/r/cmd/{a}" for a in (*NPCC_AGENTS, "G25")} <= center  # G25: the reference's command, to the plant
    assert "tb/r/act/*" in g["plant"][("declare_subscriber", "ingress")]


def test_chaos_picks_its_victims_among_the_scenarios_agents():
    sc = parse_scenario(npcc(deployment={"default": "dpfl"}))
    execute = victims_by_phase(sc)["execute"]
    assert {f"agent/{a}" for a in NPCC_AGENTS} <= set(execute) and "agent/G25" not in execute
    assert {"router", "plant", "center"} <= set(execute)
    assert victims_by_phase(sc, "agent/G4*")["execute"] == ("agent/G4", *(f"agent/G{i}" for i in range(40, 47)))
    with pytest.raises(ChaosError, match=r"agent/<gen> of G1\.\.G24, G26\.\.G46\)"):
        victims_by_phase(sc, "agent/G25")


def test_kundur_runs_in_process_with_its_own_reference(tmp_path, capsys):
    f = write_scenario(tmp_path / "kundur.yaml", {"name": "kundur", "plant": {"horizon": 2.0},
                                                  "grid": {"case": "kundur", "fault": "F2"},
                                                  "deployment": {"default": "dpfl"}})
    sc = load_scenario(f)
    assert sc.reference == "G1" and sc.agents == ("G2", "G3", "G4")
    assert main(["run", str(f), "--out", str(tmp_path / "run")]) == 0
    assert "average stability time G2..G4" in capsys.readouterr().out
    md = (tmp_path / "run" / "report.md").read_text()
    assert "Average stability time over G2..G4:" in md and md.count("| dpfl |") == 3
    assert png_size(tmp_path / "run" / "figures" / "omega.png") == FIGURE_PX  # few machines: the figure as ever
