"""``testbed up``: real processes over a real Zenoh router on loopback."""

import json
import os
import re
import signal
import socket
import subprocess
import time

import numpy as np
import pytest
import zenoh

from fedgrid.plant.model import GridModel
from fedgrid.testbed.contracts.rundir import read_run_dir
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.shells.inprocess import run_in_process
from tests.support import (
    SCENARIOS,
    assert_group_gone,
    cli_exe,
    port_of,
    processes,
    run_cli,
    session_as,
    start_up,
    stopped_at_exit,
    wait_for,
    wait_for_plant_step,
    write_scenario,
)


def stepping(out):
    """True once the plant's log says it has started stepping."""
    log = out / "logs" / "plant.log"
    return log.exists() and "started stepping" in log.read_text()


def assert_same_as_in_process(run_dir, scenario, model, tol=1e-9):
    ref = run_in_process(scenario, model).trajectory
    got = read_run_dir(run_dir).trajectory
    for key in ("delta", "omega", "p_u"):
        assert np.max(np.abs(got[key] - getattr(ref, key))) <= tol, key
    assert np.array_equal(got["source"], ref.source)


@pytest.fixture(scope="module")
def model():
    return GridModel.ieee39()


@pytest.mark.parametrize("name", ["f2_cpfl", "f2_dpfl"])
def test_up_and_run_give_the_same_trajectory_and_metrics(name, tmp_path, model):
    """The shipped scenarios over their first 15 s (test_multiprocess_fl.py and
    test_outages.py compare longer runs, with the learned controllers and link faults)."""
    import yaml

    raw = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    raw["plant"].update(horizon=15.0, metrics_window=15.0)
    f = write_scenario(tmp_path / f"{name}.yaml", raw)
    up_dir, run_dir = tmp_path / "up", tmp_path / "run"
    r = run_cli("up", str(f), "--out", str(up_dir), timeout=600)
    assert r.returncode == 0, r.stderr
    assert "t = " in r.stdout and "steps/s" in r.stdout  # progress lines
    assert re.search(r"^\d+ steps/s; start-up [\d.]+ s$", r.stdout, re.M)  # the summary's rate (benchmarks use it)
    assert run_cli("run", str(f), "--out", str(run_dir)).returncode == 0
    up_run, local = read_run_dir(up_dir), read_run_dir(run_dir)
    for key in ("t", "delta", "omega", "p_u", "rocof"):
        assert np.max(np.abs(up_run.trajectory[key] - local.trajectory[key])) <= 1e-9, key
    assert up_run.metrics == local.metrics
    assert [e["kind"] for e in up_run.events] == [e["kind"] for e in local.events]
    logs = {p.name for p in (up_dir / "logs").iterdir()}
    assert {"plant.log", "center.log", "aggregator.log", "router.log"} <= logs
    assert {f"agent_G{i}.log" for i in range(2, 11)} <= logs
    assert_group_gone(processes(up_dir))


def test_sigkill_of_an_agent_mid_run_is_carried_until_its_restart(tmp_path, model):
    raw = {"name": "kill_g5", "plant": {"horizon": 20.0}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}}
    f = write_scenario(tmp_path / "kill.yaml", raw)
    out = tmp_path / "run"
    proc = start_up(f, out)
    with stopped_at_exit(proc):
        wait_for(lambda: stepping(out), 60, "the plant to start stepping")
        wait_for_plant_step(out, parse_scenario(raw).activation_step + 100, 60)  # G5 has acted for 1 s
        victim = processes(out)["pids"]["agent/G5"]
        os.kill(victim, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    run = read_run_dir(out)
    lost = [e for e in run.events if e["kind"] == "peer_lost" and e.get("peer") == "agent/G5"]
    back = [e for e in run.events if e["kind"] == "peer_back" and e.get("peer") == "agent/G5"]
    assert len(lost) == 1 and len(back) == 1  # the orchestrator restarted it (testbed.runs.supervision)
    assert any(e["kind"] == "process_exit" and e["process"] == "agent/G5" for e in run.events)
    assert any(e["kind"] == "process_restarted" and e["process"] == "agent/G5" for e in run.events)
    k_lost, k_back = lost[0]["step"], back[0]["step"]
    tr = run.trajectory
    assert 0 < k_lost < k_back < len(tr["t"]) - 1  # mid-run, back before the horizon, which the run reached
    g5 = 4
    assert np.all(tr["p_u"][k_lost + 1:k_back, g5] == 0.0)
    assert np.all(tr["source"][k_lost + 1:k_back, g5] == 4)  # "missing" while it was down
    assert np.all(tr["source"][-100:, g5] == 2)  # CPFL again at the end
    assert np.any(tr["p_u"][:k_lost, g5] != 0.0)
    others = [i for i in range(10) if i != g5]
    assert np.all(tr["source"][k_lost + 1:, others] != 4)
    assert victim != processes(out)["pids"]["agent/G5"]
    assert_group_gone(processes(out))


MALFORMED_TOPICS = ["pmu/G3", "pdc", "grid", "cmd/G4", "act/G6", "cmd/G1", "ctl/sync", "ctl/ready/agent/G2", "ctl/end",
                    "fl/update/G3"]


def malformed_payloads():
    import msgpack

    from fedgrid.testbed.contracts import wire

    good_pmu = {"gen": "G3", "delta": 0.1, "omega": 0.0, "topo": 0}
    yield "random bytes", bytes(np.random.default_rng(1).integers(0, 256, 200, dtype=np.uint8))
    yield "empty", b""
    yield "wrong version", msgpack.packb({"v": 99, "kind": "pmu", "src": "x", "seq": 1, "step": 1, "t": 0.0,
                                          "body": good_pmu})
    yield "wrong kind", wire.encode("telemetry", "x", 1, 1, 0.0, {"role": "x", "stats": {}})
    yield "unknown kind", msgpack.packb({"v": 1, "kind": "boom", "src": "x", "seq": 1, "step": 1, "t": 0.0, "body": {}})
    yield "wrong array shape", wire.encode("pdc", "plant", 1, 3, 0.0, {"delta": np.zeros(3), "omega": np.zeros(10),
                                                                      "valid": np.ones(10, np.uint8), "age": np.zeros(10, np.int64), "topo": 0})
    yield "array instead of scalar", wire.encode("pmu", "plant", 1, 3, 0.0, {**good_pmu, "omega": np.zeros(3)})
    yield "NaN", wire.encode("act", "agent/G6", 1, 3, 0.0, {"gen": "G6", "p_u": float("nan"), "source": "dpfl"})
    yield "NaN in array", wire.encode("grid", "plant", 1, 3, 0.0, {"version": 5, "tripped": np.zeros((1, 2), np.int64),
                                                                  "faults": np.full((1, 3), np.nan),
                                                                  "delta_star": np.zeros(10)})
    yield "oversize", b"\x00" * (wire.MAX_PAYLOAD_BYTES + 1)
    yield "not a map", msgpack.packb([1, 2, 3])


def test_malformed_payloads_are_rejected_and_change_nothing(tmp_path, model):
    """A buggy (or compromised) process sends garbage on the topics it owns: each receiver
    drops and counts it, and the run is the clean one."""
    from fedgrid.testbed.contracts.protocol import sender_ok
    from fedgrid.testbed.shells.bus import key

    raw = {"name": "fuzz", "plant": {"horizon": 20.0}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}}
    f = write_scenario(tmp_path / "fuzz.yaml", raw)
    out = tmp_path / "run"
    proc = start_up(f, out)
    sent = 0
    with stopped_at_exit(proc):
        info = wait_for(lambda: (out / "processes.json").exists() and processes(out), 30, "processes.json")
        owners = {t: next(u for u in ("plant", "center", "agent/G2", "agent/G3", "agent/G6") if sender_ok(t, u))
                  for t in MALFORMED_TOPICS}
        sessions = {u: session_as(out, u) for u in set(owners.values())}
        try:
            wait_for(lambda: stepping(out), 60, "the plant to start stepping")
            for _ in range(3):
                for topic in MALFORMED_TOPICS:
                    for _what, payload in malformed_payloads():
                        sessions[owners[topic]].put(key(info["run_id"], topic), payload)
                        sent += 1
                time.sleep(0.5)
        finally:
            for session in sessions.values():
                session.close()
        _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert sent == 3 * len(MALFORMED_TOPICS) * len(list(malformed_payloads()))
    assert_same_as_in_process(out, parse_scenario(raw), model)
    telemetry = json.loads((out / "telemetry.json").read_text())
    for role in ["plant", "center", "agent/G3", "agent/G4", "agent/G6", "aggregator"]:
        assert telemetry[role]["rejected_wire"] > 0, role
        assert telemetry[role]["handler_errors"] == 0, role
    for reason in ("not_msgpack", "bad_version", "wrong_kind", "unknown_kind", "bad_array", "not_finite", "oversize"):
        assert sum(t.get(f"rejected_{reason}", 0) for t in telemetry.values()) > 0, reason
    assert_group_gone(processes(out))


def test_sigint_stops_the_whole_group_and_frees_the_port(tmp_path):
    out = tmp_path / "run"
    proc = start_up(SCENARIOS / "f2_cpfl.yaml", out)
    with stopped_at_exit(proc):
        wait_for(lambda: stepping(out), 60, "the plant to start stepping")
        time.sleep(1.0)
        info = processes(out)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert "interrupted" in stderr and len(stderr.strip().splitlines()) == 1
    assert_group_gone(info)
    port = port_of(info["endpoint"])
    with pytest.raises(OSError):  # nobody listens on the router's port any more
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    with socket.socket() as s:  # and a new server can take it (TIME_WAIT left aside, as servers do)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen()


def test_two_runs_at_once_do_not_interfere(tmp_path, model):
    runs = []
    for mode in ("cpfl", "dpfl"):
        raw = {"name": f"twin_{mode}", "plant": {"horizon": 10.0}, "grid": {"fault": "F2"},
               "deployment": {"default": mode}}
        f = write_scenario(tmp_path / f"{mode}.yaml", raw)
        runs.append((raw, tmp_path / mode, start_up(f, tmp_path / mode)))
    with stopped_at_exit(*(proc for _, _, proc in runs)):
        for _, _, proc in runs:
            _, stderr = proc.communicate(timeout=300)
            assert proc.returncode == 0, stderr
    a, b = (processes(out) for _, out, _ in runs)
    assert a["run_id"] != b["run_id"] and a["endpoint"] != b["endpoint"]
    for raw, out, _ in runs:
        assert_same_as_in_process(out, parse_scenario(raw), model)


def test_a_failed_start_stops_everything_with_a_reason(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        closed_port = s.getsockname()[1]
    out = tmp_path / "run"
    policy = tmp_path / "policy"
    assert run_cli("router-config", str(SCENARIOS / "f1_open_loop.yaml"), "--out", str(policy)).returncode == 0
    r = run_cli("up", str(SCENARIOS / "f1_open_loop.yaml"), "--out", str(out), "--secrets", str(policy / "secrets.json"),
                "--connect", f"tcp/127.0.0.1:{closed_port}", timeout=120)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("testbed up failed:")
    assert_group_gone(processes(out)) if (out / "processes.json").exists() else None


def test_realtime_clock_paces_the_plant(tmp_path):
    raw = {"name": "rt", "plant": {"horizon": 3.0}, "grid": {"fault": "F2"}, "runtime": {"clock": "realtime", "speed": 2.0}}
    f = write_scenario(tmp_path / "rt.yaml", raw)
    out = tmp_path / "run"
    r = run_cli("up", str(f), "--out", str(out), timeout=120)
    assert r.returncode == 0, r.stderr
    events = read_run_dir(out).events
    assert events[-1]["kind"] == "end"
    telemetry = json.loads((out / "telemetry.json").read_text())["plant"]
    wall = telemetry["wall_time"] - telemetry["started_wall"]
    assert 1.3 <= wall <= 3.0, wall  # 3 s of simulated time at 2x: 1.5 s of wall time


def test_a_remote_agent_joins_through_an_external_tls_router(tmp_path, model):
    """An external router from `testbed router-config --hosts b` (users, access control, mutual
    TLS on loopback, a certificate per user issued by router-config from a CA made here; the
    processes take theirs from the folder), `up --connect tls/... --secrets --remote agent/G3`,
    and a launcher `testbed host b --roles agent/G3 --credentials` started on its own (before
    the run: it waits for it), which starts G3: the run is the in-process run."""
    import sys

    import trustme

    from fedgrid.testbed.contracts.access import Credential, load_credential
    from fedgrid.testbed.shells.bus import Tls, free_port, open_client, port_accepts

    ca = trustme.CA()
    ca.cert_pem.write_to_path(str(tmp_path / "ca.pem"))
    ca.private_key_pem.write_to_path(str(tmp_path / "ca.key"))
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    raw = {"name": "remote", "plant": {"horizon": 5.0}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}}
    f = write_scenario(tmp_path / "remote.yaml", raw)
    policy = tmp_path / "policy"
    r = run_cli("router-config", str(f), "--out", str(policy), "--listen", endpoint, "--hosts", "b", "--tls-ca",
                str(tmp_path / "ca.pem"), "--tls-ca-key", str(tmp_path / "ca.key"))  # a certificate per user
    assert r.returncode == 0, r.stderr
    folder = str(policy / "tls")
    tls = {"client": ["--tls-ca", str(tmp_path / "ca.pem"), "--tls-cert", folder, "--tls-key", folder]}
    pem = {"client": (policy / "tls" / "agent_G3.pem", policy / "tls" / "agent_G3.key")}
    conf = (policy / "zenohd.json5").read_text()
    assert '"default_permission": "deny"' in conf and "enable_mtls" in conf and '"cert_common_names"' in conf
    for secret in ("users.txt", "secrets.json", "credentials/agent_G3.json", "credentials/host_b.json",
                   "tls/agent_G3.key", "tls/router.key"):
        assert (policy / secret).stat().st_mode & 0o777 == 0o600, secret
    router = subprocess.Popen([sys.executable, "-m", "fedgrid.testbed.shells.router", "--config", str(policy / "zenohd.json5")],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = tmp_path / "run"
    with stopped_at_exit(router):
        wait_for(lambda: port_accepts(port), 10, "the router")
        g3 = load_credential(policy / "credentials" / "agent_G3.json")
        stranger = trustme.CA().issue_cert("fedgrid-client", common_name="agent/G3")  # signed by another CA
        stranger.cert_chain_pems[0].write_to_path(str(tmp_path / "stranger.pem"))
        stranger.private_key_pem.write_to_path(str(tmp_path / "stranger.key"))
        with pytest.raises(zenoh.ZError):  # the right password, a certificate the router's CA did not sign
            open_client(endpoint, g3, Tls(str(tmp_path / "ca.pem"), str(tmp_path / "stranger.pem"),
                                          str(tmp_path / "stranger.key"))).close()
        with pytest.raises(zenoh.ZError):  # a certificate, but a wrong password
            open_client(endpoint, Credential("agent/G3", "wrong", g3.run_id), Tls(str(tmp_path / "ca.pem"),
                        str(pem["client"][0]), str(pem["client"][1]))).close()
        host = subprocess.Popen([cli_exe(), "host", "b", "--roles", "agent/G3", "--connect", endpoint, "--out",
                                 str(tmp_path / "on_b"), "--credentials", str(policy / "credentials"), *tls["client"]],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with stopped_at_exit(host):
            up = start_up(f, out, "--connect", endpoint, "--secrets", str(policy / "secrets.json"), "--remote",
                          "agent/G3", *tls["client"])
            with stopped_at_exit(up):
                _, stderr = up.communicate(timeout=120)
                assert up.returncode == 0, stderr
            assert host.wait(timeout=30) == 0
        info = processes(out)
        assert "agent/G3" not in info["pids"] and info["remote"]["agent/G3"]["host"] == "host/b"
        assert info["run_id"] == g3.run_id
    assert_same_as_in_process(out, parse_scenario(raw), model)
    assert_group_gone(info)
