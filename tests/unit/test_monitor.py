"""The monitor's view, drawn from its state and a clock alone (no processes; the pty test is in
tests/system/test_monitor_pty.py)."""

import math
import re
import time

from rich.console import Console

from fedgrid.testbed.tools.monitor import SILENT_S, MonitorState, render, sparkline

T0 = 1_700_000_000.0  # a wall clock (s since the epoch) for the updates and the view


def text_of(state: MonitorState, now: float, **kw) -> str:
    console = Console(width=160, record=True)
    console.print(render(state, now, **kw))
    return console.export_text()


def test_the_view_from_state_alone():
    st = MonitorState("r1")
    st.on_event("phase", "train", None)
    st.on_telemetry("aggregator", {"phase": "train", "round": 3, "rounds": 20, "participants": 8, "last_loss": 2.5e-4,
                                   "weight:G10": 0.1486, "updates_in": 2}, at=T0)
    st.on_alive("agent/G3", True)
    st.on_event("process_killed", "aggregator killed (SIGKILL)", None)
    text = text_of(st, T0 + 0.5)
    assert "federated training, round 4 of 20 (3 done)" in text
    assert "participants 8" in text and "G10 0.149" in text and "aggregator killed" in text
    assert "no telemetry" not in text and "waiting" not in text and "flagged" not in text
    st.on_telemetry("aggregator", {"phase": "train", "round": 4, "rounds": 20, "participants": 9, "strategy": "krum",
                                   "weight:G10": 0.0, "excluded": "G10"}, at=T0 + 1)
    assert "flagged (excluded by krum in round 4): G10" in text_of(st, T0 + 1.5)
    assert sparkline([-3, -1, 0, 1, 3], 3.0) == "▁▃▅▆█" and sparkline([], 1.0) == ""
    assert sparkline([5.0, -5.0], 1.0) == "█▁" and sparkline([0.0], 0.0) == "▅"  # clipped; no scale: the middle


def test_an_agent_gone_mid_run_is_offline_and_at_the_end_the_last_source_stays():
    st = MonitorState("r2")
    st.on_event("phase", "execute", None)
    for g in range(2, 11):
        st.on_alive(f"agent/G{g}", True)
    st.on_telemetry("plant", {"state": "stepping", "t": 3.0, "horizon": 20.0, **{f"src:G{g}": "nn" for g in range(1, 11)}})
    st.on_alive("agent/G9", False)
    assert st.source("G9") == "offline" and st.source("G8") == "NN"
    for g in range(2, 11):
        st.on_alive(f"agent/G{g}", False)
    st.on_telemetry("plant", {"state": "done", "t": 20.0, "horizon": 20.0, **{f"src:G{g}": "nn" for g in range(1, 11)}})
    assert {st.source(f"G{g}") for g in range(2, 11)} == {"NN"}
    assert text_of(st, st.heard_at, hint="Ctrl-C: stop the run").rstrip().endswith("Ctrl-C: stop the run")


def test_before_any_telemetry_the_view_says_it_waits_for_the_run_not_that_it_starts():
    st = MonitorState("r3", endpoint="tcp/127.0.0.1:7447")
    text = text_of(st, T0)
    assert "waiting for run r3 at tcp/127.0.0.1:7447: no telemetry yet" in text
    assert "starting" not in text and "phase" not in text
    st.on_telemetry("orchestrator", {"phase": "execute"}, at=T0 + 1)
    text = text_of(st, T0 + 1.2)
    assert "phase: execution" in text and "waiting" not in text


def test_a_run_gone_quiet_is_said_to_have_ended_or_died_and_the_view_recovers_when_telemetry_returns():
    assert SILENT_S + 0.25 < 5.0  # said within 5 s of the last telemetry, a frame (0.25 s) included
    st = MonitorState("r4")
    st.on_event("phase", "execute", None)
    st.on_telemetry("plant", {"state": "stepping", "t": 12.345, "horizon": 60.0, "w:G1": 0.001}, at=T0)
    assert "no telemetry" not in text_of(st, T0 + SILENT_S - 0.1)
    text = text_of(st, T0 + SILENT_S + 0.3)
    clock = re.escape(time.strftime("%H:%M:%S", time.localtime(T0)))
    assert re.search(rf"no telemetry for {SILENT_S:.0f} s: the run has ended or died; last seen phase execution at "
                     rf"t = 12\.35 s \({clock}\)", text), text
    assert "no telemetry for 30 s" in text_of(st, T0 + 30.2)
    st.on_telemetry("plant", {"state": "stepping", "t": 13.0, "horizon": 60.0, "w:G1": 0.001}, at=T0 + 31)  # back
    text = text_of(st, T0 + 31.5)
    assert "no telemetry" not in text and "t = 13.00 / 60 s (stepping)" in text


def test_a_plant_gone_mid_run_is_no_end_but_gone_after_done_it_is():
    st = MonitorState("r5")
    st.on_event("phase", "execute", None)
    st.on_alive("plant", True)
    st.on_telemetry("plant", {"state": "stepping", "t": 3.0}, at=T0)
    st.on_alive("plant", False, at=T0 + 1)
    assert st.ended_at is None  # killed under the view: it stays, and says so once quiet
    st.on_alive("plant", True)
    st.on_telemetry("plant", {"state": "done", "t": 20.0}, at=T0 + 2)
    st.on_alive("plant", False, at=T0 + 3)
    assert st.ended_at == T0 + 3
    other = MonitorState("r6")
    other.on_event("phase", "execute", None)
    other.on_event("end", "horizon reached", 20.0, at=T0 + 4)
    assert other.ended_at == T0 + 4


def test_every_omega_trend_row_shares_one_scale_shown_in_the_header():
    st = MonitorState("r7", generators=("G1", "G2"))
    st.on_event("phase", "execute", None)
    for k in range(40):  # two settled machines, G2's swing a tenth of G1's
        w = 0.012 * math.sin(k / 3)
        st.on_telemetry("plant", {"state": "stepping", "t": k / 2, "w:G1": w, "w:G2": w / 10}, at=T0 + k / 2)
    text = text_of(st, T0 + 20)
    scale = max(abs(0.012 * math.sin(k / 3)) for k in range(40))
    assert f"omega trend (±{scale:.2g} rad/s)" in text and "±0.012 rad/s" in text
    rows = {m.group(1): m.group(2) for m in re.finditer(r"\n(G\d+)\s.*?([▁▂▃▄▅▆▇█]{40})", text)}
    assert set(rows) == {"G1", "G2"}
    assert len(set(rows["G1"])) == 8 and set(rows["G2"]) <= set("▄▅")  # G1 spans the scale; G2 stays near 0
    per_row = MonitorState("r8", generators=("G1",))  # alone, G2's swing fills the scale: the scale is the data's
    for k in range(40):
        per_row.on_telemetry("plant", {"w:G1": 0.0012 * math.sin(k / 3)}, at=T0)
    assert "±0.0012 rad/s" in text_of(per_row, T0)


def test_under_testbed_up_the_orchestrator_alive_is_telemetry_heard():
    """The orchestrator's session sends its own telemetry only to others: the view under
    testbed up's bars hears the orchestrator from its ticks, so a phase whose processes are
    still starting is not said to be dead."""
    import io

    from fedgrid.testbed.contracts.scenario import parse_scenario
    from fedgrid.testbed.tools.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    sc = parse_scenario({"name": "bars", "plant": {"horizon": 6.0}, "grid": {"fault": "F2"},
                         "deployment": {"default": "cpfl"}})
    progress = Progress(sc, Terminal())
    try:
        progress.attach("r9")
        assert progress.monitor.silence(time.time()) == "waiting for run r9: no telemetry yet"
        progress.start_phase("execute", False)
        progress.tick()
        assert progress.monitor.phase == "execute" and progress.monitor.silence(time.time()) is None
    finally:
        progress.close()
