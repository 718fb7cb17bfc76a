"""What a shell may read from a role is ``protocol.Role``'s interface, and the delivery rules
are written once (``shells.delivery``), for both shells."""

import ast
import re
from pathlib import Path

from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.wire import Message
from fedgrid.testbed.shells.delivery import Delivery
from tests.support import ROOT

# the code that drives roles: both shells, the delivery rules, the in-process phase driver
DRIVERS = ("testbed/shells/node.py", "testbed/shells/inprocess.py", "testbed/shells/delivery.py",
           "testbed/runs/pipeline.py")
ROLE_DIRS = ("plant/roles", "agents/roles", "server/roles")


def interface() -> set[str]:
    """Role's public names: class attributes, methods, properties, and what its ``__init__`` sets."""
    names = {n for n in vars(Role) if not n.startswith("_")}
    init = ast.parse(Path(ROOT / "testbed/contracts/protocol.py").read_text())
    for node in ast.walk(init):
        if isinstance(node, ast.ClassDef) and node.name == "Role":
            for f in node.body:
                if isinstance(f, ast.FunctionDef) and f.name == "__init__":
                    names |= {t.attr for n in ast.walk(f) if isinstance(n, (ast.Assign, ast.AnnAssign))
                              for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
                              if isinstance(t, ast.Attribute)}
    return names


def read_from_roles(path: Path) -> set[str]:
    """Every attribute the module reads or calls on a role: ``role.x``, ``main.x``, ``<...>.role.x``."""
    found = set()
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.Attribute):
            v = n.value
            if (isinstance(v, ast.Name) and v.id in ("role", "main")) or (isinstance(v, ast.Attribute) and v.attr == "role"):
                found.add(n.attr)
    return found


def test_the_shells_read_nothing_of_a_role_but_its_interface():
    allowed = interface()
    assert {"outputs", "events", "stepping", "failure", "done", "notes", "stats"} <= allowed
    for rel in DRIVERS:
        text = (ROOT / rel).read_text()
        assert "getattr(role" not in text and "getattr(self.role" not in text, rel
        extra = read_from_roles(ROOT / rel) - allowed
        assert not extra, f"{rel} reads {sorted(extra)} of a role, which protocol.Role does not state"


def test_no_role_checks_the_sender_itself():
    """The delivery binds every message to its topic's owner; a role that compared
    ``msg.src`` would be a second, diverging rule."""
    check = re.compile(r"msg\.src\s*(==|!=|\bin\b|\bnot in\b)")
    for d in ROLE_DIRS:
        for path in sorted((ROOT / d).glob("*.py")):
            assert not check.search(path.read_text()), f"{path.relative_to(ROOT)} checks msg.src"


class Worker(Role):
    """A role with work: it records the order of what it was told."""

    name = "agent/G2"
    subscriptions = ("fl/global",)

    def __init__(self):
        super().__init__()
        self.log = []

    def warm_up(self):
        self.log.append("warm_up")

    def work(self, topic, msg):
        return (_double, (msg.body["round"],))

    def take_work(self, msg, result):
        self.log.append(("result", msg.seq, result))

    def handle(self, topic, msg, now):
        self.log.append(("message", msg.seq))
        return [Out("fl/update/G2", "fl_update", {})]

    def on_peer(self, peer, alive, now):
        self.log.append(("peer", peer, alive))
        return []


def _double(x, pulse=None):
    if pulse is not None:
        pulse()
    return 2 * x


def _global(seq, src="aggregator"):
    return Message("fl_global", src, seq, 0, None, {"round": seq, "params": {}, "done": 0})


def test_work_runs_before_the_message_in_place_with_the_heartbeat_or_handed_by_the_shell():
    role = Worker()
    beats = []
    role.pulse = lambda now=None: beats.append(1)
    d = Delivery(role)
    d.warm_up()
    assert d.message("fl/global", _global(1), 0.0) == [Out("fl/update/G2", "fl_update", {})]
    assert role.log == ["warm_up", ("result", 1, 2), ("message", 1)] and beats == [1]  # in place, beating
    msg = _global(2)
    assert d.job("fl/global", msg) == (_double, (2,))
    d.hand(msg, 40)  # a pool ran it: not computed again
    d.message("fl/global", msg, 0.0)
    assert role.log[-2:] == [("result", 2, 40), ("message", 2)] and beats == [1]


def test_a_wrong_sender_is_refused_before_the_role_and_its_work():
    role = Worker()
    d = Delivery(role)
    assert d.job("fl/global", _global(1, src="agent/G3")) is None
    assert d.message("fl/global", _global(1, src="agent/G3"), 0.0) == []
    assert role.log == [] and d.rejects == {"wrong_src": 1} and d.refused_by_topic == {"fl/global": 1}
    assert d.received == 0


def test_peers_floods_and_what_the_role_said():
    role = Worker()
    lines = []
    d = Delivery(role, warn=lines.append)
    d.peer("agent/G2", True, 0.0)  # its own token is no news
    d.peer("aggregator", False, 1.0)
    assert role.log == [("peer", "aggregator", False)]
    d.flood("fl/global", 5, 12, 2.0)
    assert d.rejects["flood"] == 5 and d.take_notes() == ["flood on fl/global: 5 messages dropped (12 so far)"]
    assert role.notes == [] and d.take_notes() == []
    for _ in range(25):
        d.message("fl/global", _global(1, src="center"), 0.0)
    assert len(lines) == 20 and "wrong_src" in lines[0]  # the first 20 of a reason are logged
