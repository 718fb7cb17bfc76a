"""The control center role: CPFL from every PMU and the current topology (sans-IO).

It receives the aligned PMU frames of each step from the phasor data concentrator (``pdc``)
and the breaker state (``grid``, versioned). Once it has the frame of step k and the breaker
state that frame was taken under, it sends each generator under ``cpfl`` (the others do not
listen) its CPFL set-point ``P_u = -(P_a - P_d)`` and the label ``P_a = P_m - P_e`` on
``cmd/<Gi>``. Before activation
the set-point is 0 and the label is still sent. A PMU missing from a frame (``valid = 0``)
is replaced by its last value, a late one (``age > 0``) is the measurement of its own step,
and the command says how old the value used is (``stale``, steps); telemetry counts the
stale generators of the last frame and the oldest value in use.

On start it asks the plant for the breaker state and delta* in force (``get grid``): a
center restarted mid-run continues with the right topology and set-point.

Block collection: a ``pdc_block`` (steps ``step .. step + n - 1``, one breaker state) is
labelled the same way, step by step, and answered with one ``cmd_block`` per agent.
"""

from __future__ import annotations

import numpy as np

from fedgrid.agents.attacks import Measurements
from fedgrid.plant.model import GridModel
from fedgrid.plant.reduction import Topology
from fedgrid.server.roles.center_laws import CenterLaws
from fedgrid.testbed.contracts.adversaries import MEASUREMENT
from fedgrid.testbed.contracts.names import CENTER
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.scenario import Scenario, check_model

GRID_WAIT_S = 0.5  # wall s: a frame taken under an unknown breaker state waits at most this


class CenterRole(Role):
    name = CENTER
    subscriptions = ("ctl/sync", "ctl/end", "pdc", "grid")

    def __init__(self, scenario: Scenario, model: GridModel):
        super().__init__()
        check_model(scenario, model)
        self.dt = scenario.plant.dt
        self.model = model
        self.gens = scenario.generators  # the columns of the frames and of every array here
        self.n_gen = n = len(self.gens)
        self.i_ref = scenario.reference_index  # the plant's own machine: no cmd_block in a block collection
        self.cmd_topics = tuple(f"cmd/{g}" for g in self.gens)
        self.law = CenterLaws(scenario, model)
        self.delta = model.machines.delta0.copy()
        self.omega = np.zeros(n)
        self.measured_step = np.full(n, -1)  # step of the last valid measurement per generator
        self.k = -1  # the last step seen
        self.waiting_topo: int | None = None  # a frame waits for this breaker-state version
        self.deadline: float | None = None
        self.version = 0
        self.commands = 0
        self.stale_commands = 0
        self.block = None  # a pdc_block waiting for its breaker state
        self.stale_pmus = 0  # generators whose value in the last frame is not of its step
        self.max_pmu_age = 0  # steps: the oldest value used for the last command
        # commands go only where a controller uses them (a law computed by the center: cpfl)
        self.cmd_to = self.law.commanded
        # false data on the PDC feed (scenario.adversaries, target pdc): the entries as they come in
        self.fdi: dict[int, Measurements] = {}
        for g in self.gens:
            on_feed = tuple(a for a in scenario.adversaries if a.stage == MEASUREMENT and a.target == "pdc" and g in a.gens)
            if on_feed:
                self.fdi[self.gens.index(g)] = Measurements(on_feed, scenario.seed, self.gens.index(g), self.dt)

    def start(self, now):
        return [Out("grid", "get", {})]

    def handle(self, topic, msg, now):
        # frames and breaker states: their topics are the plant's (the delivery checked the sender)
        if msg.kind == "pdc" and msg.step is not None:
            return self._on_frame(msg, now)
        if msg.kind == "grid":
            return self._on_grid(msg)
        if msg.kind == "pdc_block" and msg.step is not None:
            return self._on_block(msg, now)
        self.rejected += 1
        return []

    def _on_block(self, msg, now) -> list[Out]:
        if msg.step <= self.k or msg.body["delta"].shape[1] != self.n_gen:  # stale, or not this run's generators
            self.rejected += 1
            return []
        out = self._label_block() if self.block is not None else []
        self.block = msg
        if msg.body["topo"] > self.version:
            self.waiting_topo = msg.body["topo"]
            self.deadline = now + GRID_WAIT_S
            return out
        return out + self._label_block()

    def _label_block(self) -> list[Out]:
        msg, self.block = self.block, None
        self.waiting_topo = self.deadline = None
        # writable copies: a read-only array (as decoded) would make numba compile another
        # specialization of accelerating_power on the first block (~2 s, past the plant's deadline)
        delta, omega = np.array(msg.body["delta"]), np.array(msg.body["omega"])
        n = len(delta)
        p_a = np.empty((n, self.n_gen))
        p_u = np.zeros((n, self.n_gen))
        law = self.law
        for j in range(n):
            k = msg.step + j
            law.at_step(k, delta[j], omega[j])
            p_a[j] = law.labels(delta[j])
            if law.active(k):
                p_u[j] = law.setpoints(p_a[j], omega[j], delta[j])
        self.k = msg.step + n - 1
        self.commands += n
        t = msg.step * self.dt
        return [Out(self.cmd_topics[i], "cmd_block", {"gen": self.gens[i], "p_a": p_a[:, i].copy(),
                                                      "p_u": p_u[:, i].copy()}, step=msg.step, t=t)
                for i in self.cmd_to if i != self.i_ref]

    def _on_frame(self, msg, now) -> list[Out]:
        if msg.step <= self.k or len(msg.body["delta"]) != self.n_gen:
            self.rejected += 1  # late or duplicate, or not this run's generators
            return []
        out = self._compute() if self.waiting_topo is not None and self.block is None else []  # never got its breaker state
        measured = msg.step - msg.body["age"]
        valid = msg.body["valid"].astype(bool) & (measured > self.measured_step)  # never older than what it has
        self.k = msg.step
        self.delta[valid] = msg.body["delta"][valid]
        self.omega[valid] = msg.body["omega"][valid]
        for i, fdi in self.fdi.items():  # a compromised feed: what the center takes in is false
            if valid[i]:
                self.delta[i], self.omega[i] = fdi.take(int(measured[i]), measured[i] * self.dt, float(self.delta[i]),
                                                        float(self.omega[i]))
        self.measured_step[valid] = measured[valid]
        if msg.body["topo"] > self.version:
            self.waiting_topo = msg.body["topo"]
            self.deadline = now + GRID_WAIT_S
            return out
        return out + self._compute()

    def _on_grid(self, msg) -> list[Out]:
        case = self.model.case
        if len(msg.body["delta_star"]) != self.n_gen:
            self.rejected += 1
            return []
        try:
            tripped = frozenset(case.find_branch(int(a), int(b)) for a, b in msg.body["tripped"])
            faults = tuple(sorted(
                (case.bus_index[int(bus)], None if r == 0.0 and x == 0.0 else complex(r, x))
                for bus, r, x in msg.body["faults"]))
        except KeyError:
            self.rejected += 1
            return []
        version = msg.body["version"]
        if version < self.version:
            self.rejected += 1
            return []
        if msg.step is not None and self.law.active(msg.step):  # delta* is fixed: take the plant's
            self.law.learn(np.array(msg.body["delta_star"]), msg.step)
        if version == self.version:
            return []  # e.g. the answer to get grid at a normal start
        try:
            self.law.couple(Topology(tripped, faults))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):  # a breaker state the network cannot take
            self.rejected += 1
            return []
        self.version = version
        if self.waiting_topo is not None and self.version >= self.waiting_topo:
            return self._label_block() if self.block is not None else self._compute()
        return []

    def on_timer(self, now):
        if self.deadline is not None and now >= self.deadline:
            return self._label_block() if self.block is not None else self._compute()
        return []

    def next_deadline(self):
        return self.deadline

    def _compute(self) -> list[Out]:
        k, law = self.k, self.law
        self.waiting_topo = self.deadline = None
        law.at_step(k, self.delta, self.omega)
        p_a = law.labels(self.delta)
        if law.active(k):
            p_u = law.setpoints(p_a, self.omega, self.delta)
        else:
            p_u = np.zeros(self.n_gen)
        age = k - self.measured_step
        self.commands += 1
        self.stale_pmus = int(np.count_nonzero(age))
        self.max_pmu_age = int(age.max())
        self.stale_commands += int(self.max_pmu_age > 0)
        t = k * self.dt
        p_u, p_a, age = p_u.tolist(), p_a.tolist(), age.tolist()
        return [Out(self.cmd_topics[i], "cmd", {"gen": self.gens[i], "p_u": p_u[i], "p_a": p_a[i], "stale": age[i]},
                    step=k, t=t)
                for i in self.cmd_to]

    def stats(self) -> dict:
        return {"step": self.k, "commands": self.commands, "stale_commands": self.stale_commands,
                "stale_pmus": self.stale_pmus, "max_pmu_age": self.max_pmu_age,
                "topology_version": self.version, "rejected": self.rejected}
