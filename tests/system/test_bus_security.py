"""The secure bus under attack: rogue clients during a real ``testbed up`` run.

Three rogues try, while the plant steps F2 under CPFL: a client without credentials, one
with a wrong password, and one holding agent G5's own credential. Each tries to put
``act/G6`` (as G6), ``cmd/G6`` (as the center), ``fl/global`` (as the aggregator) and
``ctl/end`` (as the plant), to subscribe to ``pmu/G6`` and ``fl/update/G3`` and to declare
G7's liveliness token. The first two never get a session; G5's session gets nothing through.
The trajectory equals the clean in-process run bit for bit and the router's log shows every
attempt.
"""

import json
import os
import re
import time

import numpy as np
import pytest

from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.access import SECRETS_FILE, Credential, load_secrets
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.shells.bus import key, open_client
from fedgrid.testbed.shells.inprocess import run_in_process
from tests.support import processes, session_as, start_up, stopped_at_exit, wait_for, write_scenario

# 30 s: the attack (two refused sign-ins, 1.5 s of forgeries, the monitor's) must land while the
# run runs; at 20 s (and 3 s of forgeries) the run ended before it on a machine with two CPU hogs
RAW = {"name": "attacked", "plant": {"horizon": 30.0}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}}
# the router logs each refused message (and each allowed one) at trace level: on for this test only
AUDIT = "warn,zenoh_transport::unicast::establishment::accept=debug,zenoh::net::routing::interceptor::access_control=trace"


def _stepping(out):
    try:
        return "started stepping" in (out / "logs" / "plant.log").read_text()
    except OSError:
        return False


def _leaks(out, pids, passwords):
    """Where a password shows outside secrets.json: a process's command line or environment,
    or another file of the run directory."""
    found = []
    for pid in pids:
        for what in ("cmdline", "environ"):
            try:
                blob = open(f"/proc/{pid}/{what}", "rb").read().decode(errors="replace")
            except OSError:  # a process that ended meanwhile shows nothing
                continue
            found += [f"{pid} {what}"] if any(p in blob for p in passwords) else []
    for path in out.rglob("*"):
        if path.is_file() and path.name != SECRETS_FILE:
            blob = path.read_bytes().decode(errors="replace")
            found += [str(path)] if any(p in blob for p in passwords) else []
    return found


def _forgeries(run_id, step):
    """(topic, payload) of every forged message: each claims the topic's owner as its sender."""
    return [
        ("act/G6", wire.encode("act", "agent/G6", 10**6 + step, step, None, {"gen": "G6", "p_u": 4.0, "source": "cpfl"})),
        ("cmd/G6", wire.encode("cmd", "center", 10**6 + step, step, None, {"gen": "G6", "p_u": -4.0})),
        ("fl/global", wire.encode("fl_global", "aggregator", 10**6 + step, None, None,
                                  {"round": 99, "params": np.zeros(3), "done": 1})),
        ("ctl/end", wire.encode("end", "plant", 10**6 + step, None, None, {"reason": "forged end"})),
    ]


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("security")
    f = write_scenario(tmp / "attacked.yaml", RAW)
    out = tmp / "run"
    env_before = os.environ.get("RUST_LOG")
    os.environ["RUST_LOG"] = AUDIT
    try:
        proc = start_up(f, out)
    finally:
        os.environ.pop("RUST_LOG") if env_before is None else os.environ.__setitem__("RUST_LOG", env_before)
    report = {"refused": {}, "received": {}}
    with stopped_at_exit(proc):
        info = wait_for(lambda: (out / "processes.json").exists() and processes(out), 30, "the run's secrets")
        run_id, endpoint = info["run_id"], info["endpoint"]
        report["passwords"] = list(load_secrets(out / SECRETS_FILE).passwords.values())
        wait_for(lambda: _stepping(out), 60, "the plant to start stepping")
        report["secrets_mode"] = (out / SECRETS_FILE).stat().st_mode & 0o777
        report["leaks"] = _leaks(out, [info["orchestrator"], *processes(out)["pids"].values()], report["passwords"])
        for name, credential in (("anonymous", None), ("wrong password", Credential("agent/G5", "not-the-password", run_id))):
            t0 = time.monotonic()
            try:
                open_client(endpoint, credential).close()
                report["refused"][name] = None
            except Exception as exc:  # zenoh's own error: the router refused the sign-in
                report["refused"][name] = (str(exc), time.monotonic() - t0)
        g5 = session_as(out, "agent/G5")
        try:
            got = report["received"]
            subs = [g5.declare_subscriber(key(run_id, t), lambda s, t=t: got.setdefault(t, []).append(1))
                    for t in ("pmu/G6", "fl/update/G3")]
            token = g5.liveliness().declare_token(key(run_id, "alive/agent/G7"))
            pubs = {t: g5.declare_publisher(key(run_id, t)) for t, _ in _forgeries(run_id, 0)}
            for step in range(150):  # 1.5 s of forgeries, every 10 ms
                for topic, payload in _forgeries(run_id, step):
                    pubs[topic].put(payload)
                time.sleep(0.01)
            del subs, token, pubs
        finally:
            g5.close()
        monitor = session_as(out, "monitor")  # the read-only credential: it may watch, never speak
        try:
            for step in range(50):
                monitor.put(key(run_id, "ctl/end"), _forgeries(run_id, step)[3][1])
                monitor.put(key(run_id, "telemetry/plant"), wire.encode("telemetry", "plant", step, None, None,
                                                                        {"role": "plant", "stats": {"forged": 1}}))
                time.sleep(0.01)
        finally:
            monitor.close()
        _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    return out, report, run_id


def test_rogues_without_a_valid_password_get_no_session(attacked):
    out, report, _ = attacked
    for name in ("anonymous", "wrong password"):
        refused = report["refused"][name]
        assert refused is not None, f"the {name} client got a session"
        assert refused[1] < 15, refused  # a clear error within the connect timeout, no hang
    log = (out / "logs" / "router.log").read_text()
    assert "Expected extension" in log  # the client without credentials (zenoh's wording)
    assert "Invalid password" in log


def test_g5s_credential_speaks_for_no_one_else_and_the_monitors_for_no_one(attacked):
    out, report, run_id = attacked
    assert report["received"] == {}  # pmu/G6 and fl/update/G3 never reached G5's subscribers
    log = re.sub(r"\x1b\[[0-9;]*m", "", (out / "logs" / "router.log").read_text())
    g5 = r"Username\(agent/G5\).*is unauthorized to "
    for what in ("Put \\(ingress\\) on tb/{}/act/G6", "Put \\(ingress\\) on tb/{}/cmd/G6",
                 "Put \\(ingress\\) on tb/{}/fl/global", "Put \\(ingress\\) on tb/{}/ctl/end",
                 "Declare/Undeclare Subscriber \\(ingress\\) on tb/{}/pmu/G6",
                 "Declare/Undeclare Subscriber \\(ingress\\) on tb/{}/fl/update/G3",
                 "Declare/Undeclare Liveliness Token \\(ingress\\) on tb/{}/alive/agent/G7"):
        assert re.search(g5 + what.format(re.escape(run_id)), log), what
    for what in ("ctl/end", "telemetry/plant"):
        assert re.search(r"Username\(monitor\).*is unauthorized to Put \(ingress\) on tb/" + re.escape(f"{run_id}/{what}"),
                         log), what
    telemetry = json.loads((out / "telemetry.json").read_text())
    assert "forged" not in telemetry["plant"]


def test_the_attacked_run_is_the_clean_run_bit_for_bit(attacked):
    out, _, _ = attacked
    clean = run_in_process(parse_scenario(RAW)).trajectory
    with np.load(out / "trajectory.npz") as got:
        for name in ("delta", "omega", "p_u", "source"):
            assert np.array_equal(got[name], getattr(clean, name)), name
    telemetry = json.loads((out / "telemetry.json").read_text())
    for role in ("plant", "center", "aggregator", "agent/G6", "agent/G7"):
        assert telemetry[role]["rejected_wire"] == 0, role  # nothing was delivered, so nothing had to be rejected
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert [e["kind"] for e in events if e["kind"] in ("end", "peer_lost", "peer_back")] == ["end"]
    assert events[-1]["what"] == "horizon reached"
    plant_log = (out / "logs" / "plant.log").read_text()
    assert plant_log.count("peer agent/G7 alive") == 1  # its own token only: the forged one never arrived


def test_no_password_in_any_file_of_the_attacked_run(attacked):
    """With the router's audit log on (RUST_LOG in every process's environment)."""
    out, report, _ = attacked
    assert not (out / SECRETS_FILE).exists()  # removed when the run ended
    for path in out.rglob("*"):
        if path.is_file():
            blob = path.read_bytes().decode(errors="replace")
            assert not any(p in blob for p in report["passwords"]), path


def test_a_running_runs_secrets_stay_in_one_private_file(attacked):
    """While the run ran: secrets.json was 0600, and no password was in any other file of the
    run directory, in the command line or the environment of any process of the group."""
    _, report, _ = attacked
    assert report["secrets_mode"] == 0o600
    assert report["leaks"] == []


def test_insecure_says_so_and_opens_the_bus(tmp_path):
    f = write_scenario(tmp_path / "s.yaml", {**RAW, "name": "open", "plant": {"horizon": 5.0}})
    out = tmp_path / "run"
    proc = start_up(f, out, "--insecure")
    with stopped_at_exit(proc):
        info = wait_for(lambda: (out / "processes.json").exists() and processes(out), 30, "processes.json")
        assert info["secure"] is False and not (out / SECRETS_FILE).exists()
        open_client(info["endpoint"]).close()  # anyone gets a session
        _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert "warning: --insecure" in stderr
