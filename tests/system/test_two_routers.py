"""Two linked Zenoh routers, the way two hosts would have them: router A (the hub, from
``router-config`` for linked routers) and router B, whose configuration ``connect``s to A's
endpoint and signs in there as the run's ``router`` user. Both check passwords and enforce
the run's access control; the link carries every topic of the run, the clients of either
router stay held to their own rules. A federated training on Kundur is split: plant,
center, aggregator and G2 on A (``testbed up --connect A --remote agent/G3,agent/G4``), G3
and G4 on B in every phase, started there by B's launcher (``testbed host b --connect B``).
Under lockstep the model and the trajectory are the in-process run's, bit for bit. Once on
loopback, once with B, its launcher and its agents in a network namespace joined to the root
namespace by a veth pair (skipped where the machine does not allow it). These links are plain
TCP (``--insecure-link``); over mutual TLS, with the hub known by its certificate:
``test_linked_tls.py``."""

import json
import os
import secrets as token_source
import shutil
import socket
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest
import zenoh

from fedgrid.testbed.contracts.access import ROUTER_USER, Credential, rate_caps
from fedgrid.testbed.contracts.rundir import read_run_dir
from fedgrid.testbed.contracts.scenario import parse_scenario
from fedgrid.testbed.shells.bus import free_port, key, open_client
from fedgrid.testbed.tools.router_config import secrets_for, write_router_config
from tests.support import assert_group_gone, cli_exe, processes, start_up, wait_for, write_scenario
from tests.support.processes import stop_with_sigint

RAW = {"name": "linked", "plant": {"horizon": 3.0}, "grid": {"fault": "F2"}, "deployment": {"default": "cpfl"}}


def accepts(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


def in_ns(ns: str | None, argv: list[str]) -> list[str]:
    return ["ip", "netns", "exec", ns, *argv] if ns else argv


def started(stack: ExitStack, argv: list[str], log: Path) -> subprocess.Popen:
    """``argv`` started with its output in ``log``, stopped by its handle when ``stack`` closes."""
    fh = stack.enter_context(open(log, "w"))
    proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT)
    stack.callback(stop_with_sigint, proc)
    return proc


def router(stack: ExitStack, config: Path, log: Path, ns: str | None = None) -> subprocess.Popen:
    return started(stack, in_ns(ns, [sys.executable, "-m", "fedgrid.testbed.shells.router", "--config", str(config)]),
                   log)


def embedded_router(stack: ExitStack, secrets, endpoint: str, log: Path) -> subprocess.Popen:
    """The embedded router as ``testbed up`` starts it (``--listen --secrets-fd``), listening
    at ``endpoint``, stopped by its handle when ``stack`` closes."""
    r, w = os.pipe()
    os.write(w, secrets.to_json().encode())
    os.close(w)
    fh = stack.enter_context(open(log, "w"))
    proc = subprocess.Popen([sys.executable, "-m", "fedgrid.testbed.shells.router", "--listen", endpoint,
                             "--secrets-fd", str(r)], stdout=fh, stderr=subprocess.STDOUT, pass_fds=[r])
    os.close(r)
    stack.callback(stop_with_sigint, proc)
    return proc


def linked_policy(tmp_path: Path, a: str, b: str, raw: dict = RAW):
    """The scenario file, the run's secrets (with a launcher on host ``b``) and both routers'
    configurations (A at ``a``, B at ``b``)."""
    f = write_scenario(tmp_path / "linked.yaml", raw)
    secrets = secrets_for(f, linked=True, hosts=("b",))  # plain TCP on loopback or a veth pair: --insecure-link
    conf_a = write_router_config(secrets, tmp_path / "a", a, insecure_link=True)
    conf_b = write_router_config(secrets_for(tmp_path / "a"), tmp_path / "b", b, connect_to=a,  # from A's directory
                                 insecure_link=True)
    assert conf_b.stat().st_mode & 0o777 == 0o600  # it holds the router's password
    assert not (tmp_path / "a" / "credentials" / "router.json").exists()
    for conf in (conf_a, conf_b):  # both routers drop a flood on arrival (after the file's comment line)
        assert json.loads(conf.read_text().split("\n", 1)[1])["downsampling"] == rate_caps(secrets)
    return f, secrets, conf_a, conf_b


def test_the_link_carries_the_run_and_each_router_holds_its_clients(tmp_path):
    """A put of agent G2 (on B) reaches the plant (on A), a pmu frame of the plant (on A)
    reaches G3 (on B); G2's put on G3's topic is refused by B. B with a wrong router password
    gets no link: A refuses it; B has no router user to sign in as. A here is the embedded router as ``testbed up`` starts it
    (``--listen --secrets-fd``: the hub's Zenoh id comes from the secrets)."""
    pa, pb, pc = free_port(), free_port(), free_port()
    a, b = f"tcp/127.0.0.1:{pa}", f"tcp/127.0.0.1:{pb}"
    _, secrets, _, conf_b = linked_policy(tmp_path, a, b)
    bad = conf_b.read_text().replace(secrets.passwords[ROUTER_USER], "wrong").replace(f":{pb}", f":{pc}")
    (tmp_path / "c.json5").write_text(bad)
    run = secrets.run_id
    with ExitStack() as stack:
        embedded_router(stack, secrets, a, tmp_path / "a.log")
        wait_for(lambda: accepts("127.0.0.1", pa), 10, "router A")
        for conf, port, name in ((conf_b, pb, "b"), (tmp_path / "c.json5", pc, "c")):
            router(stack, conf, tmp_path / f"{name}.log")
            wait_for(lambda port=port: accepts("127.0.0.1", port), 10, f"router {name}")
        sessions = {who: open_client(at, secrets.credential(who)) for who, at in
                    (("plant", a), ("agent/G2", b), ("agent/G3", b))}
        sessions["G4 on C"] = open_client(f"tcp/127.0.0.1:{pc}", secrets.credential("agent/G4"))
        for s in sessions.values():
            stack.callback(s.close)
        got = []
        sessions["plant"].declare_subscriber(key(run, "act/*"), lambda smp: got.append(str(smp.key_expr)))
        sessions["agent/G3"].declare_subscriber(key(run, "pmu/G3"), lambda smp: got.append(str(smp.key_expr)))
        sessions["G4 on C"].declare_subscriber(key(run, "pmu/G4"), lambda smp: got.append(str(smp.key_expr)))
        time.sleep(1.0)  # the declarations cross the link
        for who, topic in (("agent/G2", "act/G2"), ("agent/G2", "act/G3"), ("plant", "pmu/G3"), ("plant", "pmu/G4")):
            sessions[who].put(key(run, topic), b"x")
        wait_for(lambda: len(got) >= 2, 5, "the link's messages")
        time.sleep(0.5)  # what should not arrive has had its time
        assert sorted(got) == [key(run, "act/G2"), key(run, "pmu/G3")]
        with pytest.raises(zenoh.ZError):  # A knows no router with that password
            open_client(a, Credential(ROUTER_USER, "wrong", run)).close()
        with pytest.raises(zenoh.ZError):  # B knows no router user at all: nobody links to it
            open_client(b, secrets.credential(ROUTER_USER)).close()


FL_RAW = {"name": "linked_fl", "plant": {"horizon": 3.0, "metrics_window": 3.0},
          "grid": {"case": "kundur", "fault": "F2"}, "deployment": {"default": "nn"},
          "training": {"faults": ["F1", "F3"], "horizon": 3.0, "hidden": [4], "degree": 2, "batch_size": 64},
          "federation": {"rounds": 2}}
FL_ON_B = ("agent/G3", "agent/G4")


def run_linked(tmp_path: Path, raw: dict, on_b: tuple[str, ...], a_host: str, b_host: str,
               ns: str | None = None) -> tuple[Path, Path]:
    """``raw`` over A (at ``a_host``: ``testbed up --connect A --remote ...``) and B (at
    ``b_host``, in namespace ``ns``), whose roles ``on_b`` a launcher there starts in every
    phase (``testbed host b``). Returns the run directories of A and of B's launcher."""
    pa, pb = free_port(), free_port()
    a, b = f"tcp/{a_host}:{pa}", f"tcp/{b_host}:{pb}"
    f, secrets, conf_a, conf_b = linked_policy(tmp_path, a, b, raw)
    out, out_b = tmp_path / "run", tmp_path / "run_b"
    with ExitStack() as stack:
        router(stack, conf_a, tmp_path / "router_a.log")
        wait_for(lambda: accepts(a_host, pa), 10, "router A")
        router(stack, conf_b, tmp_path / "router_b.log", ns)
        wait_for(lambda: accepts(b_host, pb), 10, "router B")
        host = started(stack, in_ns(ns, [cli_exe(), "host", "b", "--roles", ",".join(on_b), "--connect", b,
                                         "--out", str(out_b), "--credentials", str(tmp_path / "b" / "credentials")]),
                       tmp_path / "host_b.log")
        up = start_up(f, out, "--connect", a, "--secrets", str(tmp_path / "a" / "secrets.json"), "--remote",
                      ",".join(on_b), "--retrain")
        stack.callback(stop_with_sigint, up)
        _, stderr = up.communicate(timeout=120)
        assert up.returncode == 0, stderr
        assert host.wait(timeout=30) == 0, (tmp_path / "host_b.log").read_text()[-2000:]
    info = processes(out)
    assert info["run_id"] == secrets.run_id and not set(on_b) & set(info["pids"])
    assert set(info["remote"]) == set(on_b) and {r["host"] for r in info["remote"].values()} == {"host/b"}
    assert_group_gone({"pids": {**info["pids"], **{n: r["pid"] for n, r in info["remote"].items()}}})
    return out, out_b


def assert_same_trajectory(got: Path, want) -> None:
    """The run directory's trajectory is ``want`` (a trajectory, or one read back) bit for bit."""
    got = read_run_dir(got).trajectory
    for name in ("delta", "omega", "p_u", "source"):
        assert np.array_equal(got[name], want[name] if isinstance(want, dict) else getattr(want, name)), name


def test_a_federation_trains_across_two_linked_routers_as_in_one_process(tmp_path):
    """Kundur with two training faults (collect twice, then 2 rounds of IIWFedAvg) and G3, G4
    on B in every phase, started by B's launcher: their recordings stay on B (kept per
    training run and merged there), their updates and the model cross the link, and the
    model and the run are the in-process run's bit for bit; no model was cached first."""
    from fedgrid.agents.policy import load_model
    from fedgrid.testbed.runs.pipeline import run_to_dir

    sc = parse_scenario(FL_RAW)
    run_to_dir(sc, tmp_path / "inproc", retrain=True, cache=tmp_path / "cache_inproc")
    out, out_b = run_linked(tmp_path, FL_RAW, FL_ON_B, "127.0.0.1", "127.0.0.1")
    assert_same_trajectory(out, read_run_dir(tmp_path / "inproc").trajectory)
    want, got = (load_model(d / "model.npz")[1] for d in (tmp_path / "inproc", out))
    assert want.keys() == got.keys() and all(np.array_equal(want[k], got[k]) for k in want)
    for g in ("G3", "G4"):  # recorded on B, not on A
        assert (out_b / "training" / "data" / f"{g}.npz").exists() and (out_b / "training" / "run2" / "data").is_dir()
        assert not (out / "training" / "data" / f"{g}.npz").exists()
    assert (out / "training" / "data" / "G2.npz").exists()
    for phase in ("collect", "train"):
        assert (out_b / "logs" / phase / "agent_G3.log").exists()


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@pytest.fixture
def two_hosts():
    """A network namespace (host B) joined to the root namespace (host A) by a veth pair:
    (namespace, A's address, B's address); removed afterwards, whatever happened."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2's ip")
    tag = token_source.token_hex(3)
    ns, va, vb = f"fgns{tag}", f"fga{tag}", f"fgb{tag}"
    used = _ip("-4", "-o", "addr").stdout
    octet = next((n for n in range(200, 255) if f"10.200.{n}." not in used), None)
    if octet is None:
        pytest.skip("no free 10.200.N.0/30 subnet")
    a, b = f"10.200.{octet}.1", f"10.200.{octet}.2"
    try:
        for step in (("netns", "add", ns), ("link", "add", va, "type", "veth", "peer", "name", vb),
                     ("link", "set", vb, "netns", ns), ("addr", "add", f"{a}/30", "dev", va), ("link", "set", va, "up"),
                     ("netns", "exec", ns, "ip", "addr", "add", f"{b}/30", "dev", vb),
                     ("netns", "exec", ns, "ip", "link", "set", vb, "up"),
                     ("netns", "exec", ns, "ip", "link", "set", "lo", "up")):
            r = _ip(*step)
            if r.returncode != 0:
                pytest.skip(f"this machine does not allow `ip {' '.join(step)}`: {r.stderr.strip()}")
        yield ns, a, b
    finally:
        _ip("link", "del", va)  # both ends
        _ip("netns", "del", ns)


def test_a_federation_trains_with_router_b_and_its_agents_in_another_network_namespace(tmp_path, two_hosts):
    """The training run above with B, its launcher and its agents in another network namespace."""
    from fedgrid.agents.policy import load_model
    from fedgrid.testbed.runs.pipeline import run_to_dir

    ns, a, b = two_hosts
    run_to_dir(parse_scenario(FL_RAW), tmp_path / "inproc", retrain=True, cache=tmp_path / "cache_inproc")
    out, _ = run_linked(tmp_path, FL_RAW, FL_ON_B, a, b, ns)
    assert_same_trajectory(out, read_run_dir(tmp_path / "inproc").trajectory)
    want, got = (load_model(d / "model.npz")[1] for d in (tmp_path / "inproc", out))
    assert all(np.array_equal(want[k], got[k]) for k in want)


def test_router_config_writes_the_hub_and_the_linked_router(tmp_path):
    """The command line: the hub with ``--linked``, then B from the hub's directory with
    ``--connect-to``; B's configuration (it holds the router's password) is 0600, and a run
    written without ``--linked`` cannot get a second router (one line, exit 2)."""
    import json
    import re

    from tests.support import run_cli

    f = write_scenario(tmp_path / "s.yaml", RAW)
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cli("router-config", str(f), "--out", str(a), "--listen", "tcp/127.0.0.1:17447", "--linked",
                   "--insecure-link").returncode == 0
    r = run_cli("router-config", str(a), "--out", str(b), "--listen", "tcp/127.0.0.1:17448",
                "--connect-to", "tcp/127.0.0.1:17447", "--insecure-link")
    assert r.returncode == 0, r.stderr
    conf = json.loads(re.sub(r"^//.*\n", "", (b / "zenohd.json5").read_text()))
    assert conf["connect"]["endpoints"] == ["tcp/127.0.0.1:17447"] and (b / "zenohd.json5").stat().st_mode & 0o777 == 0o600
    assert conf["transport"]["auth"]["usrpwd"]["user"] == ROUTER_USER
    assert ROUTER_USER not in [u.split(":")[0] for u in (b / "users.txt").read_text().splitlines()]  # none signs in to B as it
    r = run_cli("router-config", str(f), "--out", str(tmp_path / "c"), "--connect-to", "tcp/127.0.0.1:17447")
    assert r.returncode == 2 and "no 'router' user for a second router" in r.stderr and len(r.stderr.splitlines()) == 1
