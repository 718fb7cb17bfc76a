"""The plant of a block collection (``training.collection: block``), sans-IO.

The training run is offline in the paper (simulated, then learned from). Here the plant
simulates it with the reference loop (``plant.roles.reference_loop``: the events, CPFL at every
generator computed from the full state, the same physics as the lockstep run) when it is
built, before the handshake, and once every process is ready streams it in blocks of at most ``BLOCK_STEPS`` steps, one topology
version per block: ``grid`` when the breakers changed, ``pdc_block`` to the center (which
labels each step with ``P_a`` and answers every agent with a ``cmd_block``), and each agent
its own ``pmu_block``. The next block goes out when every live agent acknowledged the last
one (``ack``, sent once it recorded both halves): one round trip per block instead of
per step. A dead agent (liveliness) is not waited for; a live one that is late is waited for
(training data are worth more than time: no block is skipped), with an event every
``step_deadline_s``, and if it stays silent for ``start_timeout_s`` the collection fails
with that reason rather than leave an agent with a truncated data set.
"""

from __future__ import annotations

from itertools import pairwise

from fedgrid.plant.model import GridModel
from fedgrid.plant.roles.plant import PlantRole
from fedgrid.plant.roles.reference_loop import run_scenario
from fedgrid.testbed.contracts.protocol import Out
from fedgrid.testbed.contracts.scenario import Scenario

BLOCK_STEPS = 250


class CollectPlantRole(PlantRole):
    def __init__(self, scenario: Scenario, model: GridModel, clock: str | None = None,
                 peers: set[str] | None = None):
        super().__init__(scenario, model, "lockstep", peers)
        self.subscriptions = ("ctl/ready/**", "act/*")
        self.block = -1
        # simulated now, before the handshake: the first block's deadline must not include it
        self.blocks: list[tuple[int, int, int]] = []  # (first step, end step, topology version)
        self._simulate()

    def _simulate(self) -> None:
        result = run_scenario(self.scenario, self.model)
        self.grid.trajectory = result.trajectory
        self.events += [e for e in result.events if e.kind != "end"]
        switches = sorted(result.grid_bodies)
        n = len(result.trajectory.delta)  # the horizon's steps, or fewer if the state left the model's bounds
        cuts = sorted({0, n, *switches, *range(0, n, BLOCK_STEPS)})
        version, blocks = 0, []
        for a, b in pairwise(cuts):
            if a in switches:
                version += 1
            blocks.append((a, b, version))
        self.blocks = blocks
        self._topologies = result.grid_bodies  # the ``grid`` body after each switching step

    def _begin_step(self, now: float) -> list[Out]:
        self.block += 1
        a, b, version = self.blocks[self.block]
        tr = self.trajectory
        out: list[Out] = []
        if a in self._topologies:
            self.grid.topo_version = version
            out.append(Out("grid", "grid", self._topologies[a], step=a, t=a * self.scenario.plant.dt))
        t = a * self.scenario.plant.dt
        out.append(Out("pdc_block", "pdc_block", {"delta": tr.delta[a:b], "omega": tr.omega[a:b], "topo": version},
                       step=a, t=t)._replace(topic="pdc"))
        for g, i in zip(self.agent_of, self.agent_cols.tolist()):
            out.append(Out(f"pmu/{g}", "pmu_block", {"gen": g, "delta": tr.delta[a:b, i].copy(),
                                                      "omega": tr.omega[a:b, i].copy(), "topo": version}, step=a, t=t))
        self.intake.pending = {g for g, name in self.agent_of.items() if name in self.alive}
        self.block_sent = now
        self.deadline = now + self.scenario.runtime.step_deadline_s
        return out

    def handle(self, topic, msg, now):
        gen = msg.body.get("gen")
        a, b, _ = self.blocks[self.block] if self.block >= 0 else (None, None, None)
        if self.state != "stepping" or msg.kind != "ack" or topic[4:] != gen or gen not in self.agent_of:
            self.rejected += 1
            return []
        if msg.step != a or msg.body["n"] != b - a or gen not in self.intake.pending:
            self.intake.late_actions += 1
            return []
        self.intake.pending.discard(gen)
        return self._finish_step(now) if not self.intake.pending else []

    def on_timer(self, now: float) -> list[Out]:
        if self.state != "stepping" or self.deadline is None or now < self.deadline:
            return super().on_timer(now)
        rt = self.scenario.runtime
        late = ", ".join(sorted(self.intake.pending, key=self.index.__getitem__))
        a, b, _ = self.blocks[self.block]
        if now - self.block_sent >= rt.start_timeout_s:
            return self._fail(f"no acknowledgement of steps {a}..{b - 1} from {late} within {rt.start_timeout_s:g} s")
        self.events.append(self._event("ack_late", f"still waiting for {late} to acknowledge steps {a}..{b - 1}"))
        self.deadline = now + rt.step_deadline_s
        return []

    def _missing(self, gen: str, kind: str | None, what: str | None) -> None:
        self.intake.missing_actions += 1  # an agent that died: its data end here

    def _finish_step(self, now: float) -> list[Out]:
        out: list[Out] = []
        while True:  # a loop: with no live agent every block goes out at once
            self.intake.pending = set()
            _, b, _ = self.blocks[self.block]
            self.plant.k = b - 1  # progress for telemetry
            if self.block == len(self.blocks) - 1:
                self.done = True
                self.state = "done"
                self.deadline = None
                self.events.append(self._event("end", "horizon reached"))
                return out + [Out("ctl/end", "end", {"reason": "horizon reached"})]
            out += self._begin_step(now)
            if self.intake.pending:
                return out
