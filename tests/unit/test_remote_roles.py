"""Roles on other hosts without a process or a router: the launcher's state machine
(``runs.host.HostRole``) with a fake launcher under its ``Group``, and the orchestrator's side
(``runs.remote.RemoteLauncher``, ``RemoteHandle``) over a fake Zenoh session whose "host"
answers each ``launch`` as the launcher would. The real thing over two routers and two
network namespaces: ``tests/system/test_two_routers.py``."""

from __future__ import annotations

import signal
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fedgrid.agents.features import LocalData
from fedgrid.testbed.contracts import wire
from fedgrid.testbed.contracts.access import Secrets, grants
from fedgrid.testbed.contracts.protocol import Out, key, sender_ok
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.runs import host as host_mod
from fedgrid.testbed.runs import remote as remote_mod
from fedgrid.testbed.runs.host import HostRole
from fedgrid.testbed.runs.remote import LOST_RC, RemoteError, RemoteHandle, RemoteLauncher
from fedgrid.testbed.runs.supervisor import Group
from tests.support import write_scenario

TWO_RUNS = {"name": "two_runs", "plant": {"horizon": 2.0}, "grid": {"case": "kundur", "fault": "F2"},
            "deployment": {"default": "nn"}, "training": {"faults": ["F1", "F3"], "horizon": 2.0, "hidden": [4]},
            "federation": {"rounds": 2}}


class Child:
    """A started child of the fake launcher: runs until a signal ends it."""

    def __init__(self, pid: int):
        self.pid, self.returncode, self.signals = pid, None, []

    def poll(self):
        return self.returncode

    def wait(self, timeout=None):
        if self.returncode is None:
            raise subprocess.TimeoutExpired("child", timeout)
        return self.returncode

    def send_signal(self, sig):
        self.signals.append(sig)
        if sig in (signal.SIGTERM, signal.SIGKILL):
            self.returncode = -sig


class ChildLauncher:
    def __init__(self):
        self.started: list[tuple[str, list[str]]] = []
        self.children: dict[str, Child] = {}

    def start(self, name, argv, log_path, env, pass_fds):
        self.started.append((name, argv))
        child = self.children[name] = Child(5_000_000 + len(self.started))
        return child


def launch(serial: int, role: str = "agent/G3", op: str = "start", phase: str = "execute", run: int = 0,
           sig: int = 0, scenario: str = "name: x\n") -> Message:
    body = {"op": op, "serial": serial, "role": role, "phase": phase, "training_run": run, "clock": "",
            "signal": sig, "scenario": scenario}
    return Message("launch", "orchestrator", serial, None, None, body)


@pytest.fixture
def host(tmp_path):
    fake = ChildLauncher()
    role = HostRole("host/b", ("agent/G3", "agent/G4"), tmp_path / "b", "run1", "tcp/127.0.0.1:1", None, None,
                    Group(tmp_path / "b" / "logs", fake))
    role.start(0.0)
    return role, fake


def children(outs: list[Out]) -> dict:
    (out,) = outs
    assert out.topic == "launched/host/b" and out.kind == "launched"
    return out.body["children"]


def test_the_launcher_starts_the_role_it_serves_and_reports_its_process(host, tmp_path):
    role, fake = host
    report = children(role.on_message("launch/host/b", launch(1, phase="train"), 0.1))
    (name, argv), = fake.started
    assert name == "agent/G3" and argv[argv.index("--phase") + 1] == "train"
    assert argv[argv.index("--out") + 1] == str(tmp_path / "b") and argv[argv.index("--run-id") + 1] == "run1"
    assert (tmp_path / "b" / "scenario.yaml").read_text() == "name: x\n"  # what the orchestrator sent
    assert report == {"agent/G3": {"serial": 1, "pid": fake.children["agent/G3"].pid, "rc": None, "state": "",
                                   "frozen": False}}
    wire.SCHEMAS["launched"]["children"].check(report)


def test_the_launcher_refuses_a_role_it_does_not_serve_and_ignores_a_repeat(host):
    role, fake = host
    assert role.on_message("launch/host/b", launch(1, role="plant"), 0.1) == []
    assert fake.started == [] and role.rejected == 1 and "not a role of this host" in role.notes[-1]
    role.on_message("launch/host/b", launch(2), 0.1)
    role.on_message("launch/host/b", launch(2), 0.2)  # the same launch again
    assert len(fake.started) == 1


def test_the_launcher_passes_on_signals_and_reports_the_exit(host):
    role, fake = host
    role.on_message("launch/host/b", launch(1), 0.1)
    role.on_message("launch/host/b", launch(2, op="signal", sig=signal.SIGSTOP), 0.2)
    role.on_message("launch/host/b", launch(3, op="signal", sig=signal.SIGUSR1), 0.3)  # not one it passes on
    role.on_message("launch/host/b", launch(4, op="signal", sig=signal.SIGKILL), 0.4)
    assert fake.children["agent/G3"].signals == [signal.SIGSTOP, signal.SIGKILL]
    assert children(role.on_timer(1.0))["agent/G3"]["rc"] == -signal.SIGKILL


def test_the_launcher_stops_its_roles_when_the_orchestrator_leaves(host):
    role, fake = host
    role.on_peer("orchestrator", False, 0.1)  # not seen yet: a token of an earlier run's
    assert not role.done
    role.on_peer("orchestrator", True, 0.2)
    role.on_message("launch/host/b", launch(1), 0.3)
    role.on_peer("agent/G2", False, 0.4)
    assert not role.done
    role.on_peer("orchestrator", False, 0.5)
    assert role.done and fake.children["agent/G3"].returncode == -signal.SIGTERM


def test_the_launcher_waits_for_a_run_a_bounded_time(host):
    role, _ = host
    role.on_timer(host_mod.WAIT_FOR_RUN_S - 1)
    assert not role.done
    role.on_timer(host_mod.WAIT_FOR_RUN_S + 1)
    assert role.done and "no orchestrator" in role.notes[-1]


def recording(n: int, v: float) -> LocalData:
    return LocalData(*(np.full(n, v) for _ in LocalData.FIELDS))


def test_the_launcher_keeps_each_training_run_and_merges_them_before_training(host, tmp_path):
    """Two training faults: what collect run 1 recorded moves to ``training/run1/`` when run
    2 starts, run 2's to ``training/run2/`` when the training starts, and the training's data
    set is both, in order, as the orchestrator does with its own agents'."""
    role, fake = host
    text = write_scenario(tmp_path / "s.yaml", TWO_RUNS).read_text()
    data = tmp_path / "b" / "training" / "data" / "G3.npz"
    for serial, (phase, run) in enumerate((("collect", 0), ("collect", 1), ("train", 0)), start=1):
        role.on_message("launch/host/b", launch(serial, phase=phase, run=run, scenario=text), float(serial))
        if phase == "collect":
            data.parent.mkdir(parents=True, exist_ok=True)
            recording(2 + run, float(run)).save(data)  # what the agent leaves when it exits
            fake.children["agent/G3"].send_signal(signal.SIGTERM)
    runs = [LocalData.load(tmp_path / "b" / "training" / f"run{k}" / "data" / "G3.npz") for k in (1, 2)]
    assert [len(r) for r in runs] == [2, 3]
    assert np.array_equal(LocalData.load(data).t, [0, 0, 1, 1, 1])
    argv = fake.started[1][1]
    assert argv[argv.index("--training-run") + 1] == "1"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.fixed_dictionaries({
    "op": st.sampled_from(["start", "signal"]), "serial": st.integers(1, 5),
    "role": st.sampled_from(["agent/G3", "agent/G4", "plant", "x" * 64]),
    "phase": st.sampled_from(["collect", "train", "execute"]), "training_run": st.integers(0, 3),
    "clock": st.sampled_from(["", "lockstep", "realtime"]), "signal": st.integers(0, 64),
    "scenario": st.one_of(st.text(max_size=40), st.just(yaml.safe_dump(TWO_RUNS)))}))
def test_any_wire_valid_launch_leaves_the_launcher_standing(tmp_path_factory, body):
    """Whatever the orchestrator's credential sends (a scenario that is not one, a signal it
    does not pass on, a role it does not serve, a training run beyond the scenario's), the
    launcher answers with a report or nothing, and never raises."""
    fake = ChildLauncher()
    role = HostRole("host/b", ("agent/G3", "agent/G4"), tmp_path_factory.mktemp("b"), "r", "tcp/127.0.0.1:1", None,
                    None, Group(tmp_path_factory.mktemp("logs"), fake))
    role.start(0.0)
    msg = wire.decode(wire.encode("launch", "orchestrator", 1, None, None, body), frozenset({"launch"}))
    for t in (0.1, 0.2):
        outs = role.on_message("launch/host/b", msg, t) + role.on_timer(t)
        assert all(o.kind == "launched" for o in outs)


# --- the orchestrator's side ----------------------------------------------------------------


class Sample:
    def __init__(self, key_expr: str, payload: bytes = b"", kind=None):
        import zenoh

        self.key_expr, self.kind = key_expr, kind if kind is not None else zenoh.SampleKind.PUT
        self.payload = self
        self.data = payload

    def to_bytes(self):
        return self.data


class FakeHost:
    """A Zenoh session whose host ``host/b`` (serving ``serves``) answers every launch as the
    launcher would, through the subscriber callbacks the RemoteLauncher declared."""

    def __init__(self, serves=("agent/G3",), answer=True):
        self.serves, self.answer, self.refuse = list(serves), answer, set()
        self.subs, self.sent, self.children, self.served = {}, [], {}, 0
        self.session = self

    # the session's API, as RemoteLauncher uses it
    def declare_subscriber(self, key_expr, cb, history=False):
        self.subs[key_expr] = cb
        return self

    def liveliness(self):
        return self

    def declare_publisher(self, key_expr, congestion_control=None):
        return Publisher(self)

    def undeclare(self):
        pass

    # the host
    def report(self) -> None:
        body = {"serves": self.serves, "served": self.served, "children": self.children}
        self.subs[key("r", "launched/host/*")](Sample(key("r", "launched/host/b"),
                                                      wire.encode("launched", "host/b", 1, None, None, body)))

    def alive(self, up: bool) -> None:
        import zenoh

        self.subs[key("r", "alive/host/*")](Sample(key("r", "alive/host/b"), kind=zenoh.SampleKind.PUT if up else
                                                   zenoh.SampleKind.DELETE))

    def on_launch(self, body: dict) -> None:
        self.sent.append(body)
        if not self.answer:
            return
        self.served = body["serial"]
        if body["op"] == "start" and body["role"] in self.serves and body["role"] not in self.refuse:
            self.children[body["role"]] = {"serial": body["serial"], "pid": 777, "rc": None, "state": "S",
                                           "frozen": False}
        self.report()


class Publisher:
    def __init__(self, host: FakeHost):
        self.host = host

    def put(self, payload: bytes) -> None:
        self.host.on_launch(wire.decode(payload, frozenset({"launch"})).body)


class LocalOnly:
    def start(self, name, argv, log_path, env, pass_fds):
        return ("local", name)


def launcher(fake: FakeHost, remote=("agent/G3",)) -> RemoteLauncher:
    return RemoteLauncher(fake, "r", remote, "name: x\n", LocalOnly(), hint="--connect B")


ARGV = ["python", "-m", "fedgrid.testbed.shells.node", "agent/G3", "--phase", "collect", "--training-run", "1"]


def test_a_remote_role_starts_through_the_launcher_that_serves_it(tmp_path):
    fake = FakeHost()
    rl = launcher(fake)
    fake.alive(True)
    fake.report()
    assert rl.start("center", ARGV, tmp_path / "x.log", {}, ()) == ("local", "center")
    h = rl.start("agent/G3", ARGV, tmp_path / "x.log", {}, ())
    assert isinstance(h, RemoteHandle) and (h.host, h.pid) == ("host/b", 777)
    (body,) = fake.sent
    assert (body["op"], body["phase"], body["training_run"], body["scenario"]) == ("start", "collect", 1, "name: x\n")
    assert h.poll() is None and h.state() == "S" and not h.frozen() and Group(tmp_path).state(h) == "S"
    fake.children["agent/G3"].update(state="T")
    fake.report()
    assert Group(tmp_path).state(h) == "T"  # what the supervision's hang rule reads
    h.send_signal(signal.SIGCONT)
    assert (fake.sent[-1]["op"], fake.sent[-1]["signal"]) == ("signal", signal.SIGCONT)
    fake.children["agent/G3"].update(rc=-signal.SIGKILL, state="")
    fake.report()
    assert h.wait(1.0) == -signal.SIGKILL and h.state() is None


def test_a_launcher_that_leaves_takes_its_processes_with_it(tmp_path, monkeypatch):
    """Its processes end as killed, and their restart is a lost process at once: the
    supervision does not wait for a launcher to come back (only before a first start)."""
    said = []
    fake = FakeHost()
    rl = RemoteLauncher(fake, "r", ("agent/G3",), "name: x\n", LocalOnly(), hint="--connect B", say=said.append)
    fake.alive(True)
    fake.report()
    h = rl.start("agent/G3", ARGV, tmp_path / "x.log", {}, ())
    fake.alive(False)
    assert h.poll() == LOST_RC and rl.serving() == {}
    sent = len(fake.sent)

    def no_wait(timeout=None):
        raise AssertionError(f"the restart waited ({timeout} s) for a launcher to come back")

    monkeypatch.setattr(rl.cond, "wait", no_wait)  # every wait of the launcher is on its condition
    again = rl.start("agent/G3", ARGV, tmp_path / "x.log", {}, ())
    assert again.poll() == LOST_RC and again.pid == -1
    assert len(fake.sent) == sent and said[-1] == "agent/G3: no launcher serves it now"  # nothing asked of a host


def test_a_refused_or_unanswered_launch_is_a_lost_process_and_no_launcher_an_error(tmp_path, monkeypatch):
    said = []
    fake = FakeHost(serves=("agent/G3", "agent/G4"))
    fake.refuse = {"agent/G4"}  # it serves G4 but cannot start it (no credential there)
    rl = RemoteLauncher(fake, "r", ("agent/G3", "agent/G4", "agent/G5"), "", LocalOnly(), say=said.append)
    fake.alive(True)
    fake.report()
    lost = rl.start("agent/G4", ARGV, tmp_path / "x.log", {}, ())
    assert lost.poll() == LOST_RC and "host/b refused it" in said[-1]
    monkeypatch.setattr(remote_mod, "START_WAIT_S", 0.2)
    fake.answer = False
    assert rl.start("agent/G3", ARGV, tmp_path / "x.log", {}, ()).poll() == LOST_RC and "within" in said[-1]
    monkeypatch.setattr(remote_mod, "HOST_WAIT_S", 0.2)
    with pytest.raises(RemoteError, match="no launcher served agent/G5 .* testbed host NAME --roles agent/G5"):
        rl.start("agent/G5", ARGV, tmp_path / "x.log", {}, ())
    assert "waiting for a launcher serving" in said[-1]


def test_a_launcher_that_comes_later_is_waited_for(tmp_path):
    fake = FakeHost()
    rl = launcher(fake)
    late = threading.Timer(0.3, lambda: (fake.alive(True), fake.report()))
    late.start()
    try:
        assert rl.start("agent/G3", ARGV, tmp_path / "x.log", {}, ()).pid == 777
    finally:
        late.cancel()


# --- the bus policy of launchers -----------------------------------------------------------


def test_a_launcher_may_only_report_and_only_the_orchestrator_may_ask_it():
    s = Secrets.new("r", ("G2", "G3"), "G1", hosts=("b", "c"))
    g = grants(s)
    puts = g["host/b"][("put", "ingress")]
    assert puts == {key("r", t) for t in ("launched/host/b", "telemetry/host/b", "ctl/ready/host/b")}
    assert g["host/b"][("declare_subscriber", "ingress")] == {key("r", "launch/host/b")}  # not host/c's
    assert key("r", "launch/host/b") in g["orchestrator"][("put", "ingress")]
    assert not any(key("r", "launch/host/b") in g[u].get(("put", "ingress"), set()) for u in g if u != "orchestrator")
    assert sender_ok("launched/host/b", "host/b") and not sender_ok("launched/host/b", "host/c")
    assert sender_ok("launch/host/b", "orchestrator") and not sender_ok("launch/host/b", "agent/G2")
    with pytest.raises(ValueError, match="host name"):
        Secrets.new("r", ("G2",), "G1", hosts=("b/c",))


def test_host_credentials_must_be_the_run_s(tmp_path):
    from fedgrid.testbed.contracts.access import AccessError, write_private
    from fedgrid.testbed.runs.host import load_host_credentials

    s, other = (Secrets.new(r, ("G2", "G3"), "G1", hosts=("b",)) for r in ("r1", "r2"))
    for user in ("host/b", "agent/G2"):
        write_private(tmp_path / (user.replace("/", "_") + ".json"), s.credential(user).to_json())
    write_private(tmp_path / "agent_G3.json", other.credential("agent/G3").to_json())
    own, theirs = load_host_credentials(Path(tmp_path), "host/b", ("agent/G2",))
    assert own.run_id == "r1" and theirs["agent/G2"].user == "agent/G2"
    with pytest.raises(AccessError, match="agent/G3 are not of run r1"):
        load_host_credentials(Path(tmp_path), "host/b", ("agent/G2", "agent/G3"))
    with pytest.raises(AccessError):
        load_host_credentials(Path(tmp_path), "host/c", ("agent/G2",))
