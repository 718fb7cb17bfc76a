"""The monitor's view, drawn from its state alone (no processes; the pty test is in tests/system/test_monitor_pty.py)."""

from fedgrid.testbed.tools.monitor import MonitorState, render, sparkline


def test_the_view_from_state_alone():
    st = MonitorState("r1")
    st.on_event("phase", "train", None)
    st.on_telemetry("aggregator", {"phase": "train", "round": 3, "rounds": 20, "participants": 8, "last_loss": 2.5e-4,
                                   "weight:G10": 0.1486, "updates_in": 2})
    st.on_alive("agent/G3", True)
    st.on_event("process_killed", "aggregator killed (SIGKILL)", None)
    from rich.console import Console

    console = Console(width=140, record=True)
    console.print(render(st))
    text = console.export_text()
    assert "federated training, round 4 of 20 (3 done)" in text
    assert "participants 8" in text and "G10 0.149" in text and "aggregator killed" in text
    assert sparkline([0, 1, 2, 3]) == "▁▃▆█" and sparkline([]) == ""


def test_an_agent_gone_mid_run_is_offline_and_at_the_end_the_last_source_stays():
    from rich.console import Console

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
    console = Console(width=140, record=True)
    console.print(render(st, hint="Ctrl-C: stop the run"))
    assert console.export_text().rstrip().endswith("Ctrl-C: stop the run")
