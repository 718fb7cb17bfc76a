"""Roles on another host are supervised as local ones are: through their launcher
(``testbed host b``) the orchestrator carries out a scripted outage on a remote agent (SIGKILL,
then a new process there), sees a remote agent stopped (SIGSTOP: state ``T`` as the launcher
reads it on its host) and one deadlocked (SIGUSR1: its heartbeats stop), kills each through
the launcher and starts it again there; the run goes on to its end and nothing of either host
is left. One router (``router-config --hosts b``) on loopback, a realtime run. Each hang is
caught by its rule after at least the rule's bound, as the watchdog measured it (its event's
text); that it fires at its first look past the bound is tests/unit/test_watchdog.py's."""

import json
import os
import re
import signal
import subprocess
import sys
from contextlib import ExitStack

from fedgrid.testbed.runs.supervision import SILENT_S, STOPPED_S
from fedgrid.testbed.shells.bus import free_port, port_accepts
from fedgrid.testbed.shells.procutil import DEADLOCK_SIGNAL
from tests.support import assert_group_gone, cli_exe, pid_alive, processes, run_cli, start_up, wait_for, write_scenario
from tests.support.processes import stop_with_sigint

ON_B = ("agent/G3", "agent/G4", "agent/G5")
RAW = {"name": "remote_hangs", "plant": {"horizon": 16.0}, "grid": {"fault": "F2"},
       "deployment": {"default": "cpfl"}, "runtime": {"clock": "realtime"},
       "outages": [{"process": "agent/G3", "action": "kill", "at": 2.0, "back_at": 4.0}]}
STOPPED = r"stopped \(state T, e\.g\. SIGSTOP: a hung host\) for (\d+\.\d) s"
SILENT = r"silent: no heartbeat for (\d+\.\d) s \(bound"


def test_remote_agents_killed_stopped_or_deadlocked_are_restarted_through_their_launcher(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    f = write_scenario(tmp_path / "s.yaml", RAW)
    policy = tmp_path / "policy"
    assert run_cli("router-config", str(f), "--out", str(policy), "--listen", endpoint, "--hosts", "b").returncode == 0
    out, out_b = tmp_path / "run", tmp_path / "on_b"
    struck = {}
    with ExitStack() as stack:
        def started(argv, log):
            proc = subprocess.Popen(argv, stdout=stack.enter_context(open(log, "w")), stderr=subprocess.STDOUT)
            stack.callback(stop_with_sigint, proc)
            return proc

        started([sys.executable, "-m", "fedgrid.testbed.shells.router", "--config", str(policy / "zenohd.json5")],
                tmp_path / "router.log")
        wait_for(lambda: port_accepts(port), 10, "the router")
        host = started([cli_exe(), "host", "b", "--roles", ",".join(ON_B), "--connect", endpoint, "--out", str(out_b),
                        "--credentials", str(policy / "credentials")], tmp_path / "host.log")
        up = start_up(f, out, "--connect", endpoint, "--secrets", str(policy / "secrets.json"), "--remote", ",".join(ON_B))
        stack.callback(stop_with_sigint, up)
        wait_for(lambda: "started stepping" in (out / "logs" / "plant.log").read_text()
                 if (out / "logs" / "plant.log").exists() else False, 60, "the plant to step")
        first = processes(out)["remote"]
        for victim, sig in (("agent/G4", signal.SIGSTOP), ("agent/G5", DEADLOCK_SIGNAL)):
            os.kill(first[victim]["pid"], sig)  # on host B: the orchestrator never had these PIDs
            struck[victim] = first[victim]["pid"]
        _, stderr = up.communicate(timeout=120)
        assert up.returncode == 0, stderr[-2000:]
        assert host.wait(timeout=30) == 0
    events = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    hung = {e["process"]: e for e in events if e["kind"] == "process_hung"}
    assert set(hung) == {"agent/G4", "agent/G5"}, hung
    # the state-T rule for the stopped one, the heartbeat's for the deadlocked one, each after at least its bound
    # on the watchdog's own clock (a floor: it fails only if a rule fires early, never on a slow machine)
    stopped, silent = re.search(STOPPED, hung["agent/G4"]["what"]), re.search(SILENT, hung["agent/G5"]["what"])
    assert stopped and float(stopped[1]) >= STOPPED_S, hung["agent/G4"]["what"]
    assert silent and float(silent[1]) >= SILENT_S and not re.search(STOPPED, hung["agent/G5"]["what"]), hung
    restarted = [e["process"] for e in events if e["kind"] == "process_restarted"]
    assert sorted(restarted) == ["agent/G3", "agent/G4", "agent/G5"], restarted
    for victim in ("agent/G4", "agent/G5"):  # killed as hung (through the launcher), then started again there
        mine = [e["kind"] for e in events if e.get("process") == victim]
        assert [k for k in mine if k in ("process_hung", "process_restarted")] == ["process_hung", "process_restarted"]
    assert any(e["kind"] == "process_killed" and e["process"] == "agent/G3" for e in events)
    last = processes(out)["remote"]
    assert all(last[v]["pid"] != first[v]["pid"] for v in ON_B)  # new processes, on B
    assert json.loads((out / "metrics.json").read_text())["trajectory_complete"] is True
    assert "agent/G4 (execute) started as pid" in (tmp_path / "host.log").read_text()
    gone = {n: r["pid"] for n, r in {**first, **last}.items()} | {f"{v} struck": p for v, p in struck.items()}
    wait_for(lambda: not any(pid_alive(p) for p in gone.values()), 15, "host B's processes to be gone")
    assert_group_gone(processes(out))
