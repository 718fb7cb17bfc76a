"""The agent role of generator Gi during a grid run (sans-IO): picks the control source each step.

On the PMU frame of step k it acts at once for ``nn``, ``dpfl`` and ``none`` (and before
activation); for ``cpfl`` it uses the center's command for step k when it arrives. If the
center is gone (liveliness) or its command is later than ``command_deadline_s``, it falls
back to the scenario's ``runtime.fallback`` for that step (``nn``: the learned model).

An agent that needs the learned model (``nn``, or the ``nn`` fallback) asks the aggregator
for the global model (``get fl/model``) and answers the plant's ``sync`` only once it has
one: stepping starts with every model in place, and from then on the agent is fully local.

Emulated links (``testbed.contracts.netem``): a command lost or late on ``center->Gi`` is not waited
for; the agent uses its fallback for that step at once (and drops the command if it comes).
An agent restarted mid-run (its first PMU frame is past the set-point step) asks the plant
for delta* (``get grid``) and sets its ESS to 0 ("none") until it has delta* and, if it
needs one, the model.

With ``record=True`` (the training run) it keeps its own samples from activation on: its
PMU (omega, delta - delta*), the RoCoF from its consecutive PMU samples, t, and the label
``P_a,i`` of the center's command for the same step. Nothing else reaches it. In a block
collection the same samples arrive as its own ``pmu_block`` and ``cmd_block`` of a range
of steps; it records them and acknowledges the block to the plant (``ack``).
"""

from __future__ import annotations

import numpy as np

from fedgrid.agents import policy
from fedgrid.agents.features import LocalData
from fedgrid.agents.policy import LearnedPolicy, ModelSpec
from fedgrid.plant.laws import dpfl, feedback_linearizing
from fedgrid.testbed.contracts.netem import Links
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.scenario import Scenario

MODEL_QUERY_RETRY_S = 0.5  # wall s between asks for the global model
GRID_QUERY_RETRY_S = 0.5  # wall s between asks for delta* after a restart


class AgentRole(Role):
    def __init__(self, gen: str, scenario: Scenario, record: bool = False):
        super().__init__()
        self.gen = gen
        self.name = f"agent/{gen}"
        self.index = scenario.generators.index(gen)  # its column in per-generator arrays (delta_star of grid)
        self.n_gen = len(scenario.generators)
        ps, rt = scenario.plant, scenario.runtime
        self.mode = scenario.deployment[gen]
        self.fallback = rt.fallback
        self.subscriptions = ("ctl/sync", "ctl/end", f"pmu/{gen}") + ((f"cmd/{gen}",) if self.mode == "cpfl" or record else ())
        self.command_deadline = rt.command_deadline_s
        self.alpha, self.beta, self.dt = ps.alpha, ps.beta, ps.dt
        self.k_act = scenario.activation_step
        self.setpoint = ps.setpoint
        self.needs_model = self.mode == "nn" or (self.mode == "cpfl" and self.fallback == "nn")
        self.spec = ModelSpec.from_training(scenario.training) if scenario.training is not None else None
        self.policy: LearnedPolicy | None = None
        self.model_round = -1
        self.query_at: float | None = None
        self.model_problem = ""
        self.record = record
        self._rows: list[tuple[float, float, float, float, float]] = []
        self._recorded = -1
        self._blocks: dict[str, object] = {}  # the halves of the block being collected
        self.k = -1
        self.delta = self.omega = self.delta_star = 0.0
        self.rocof = 0.0
        self.cmd_step = -1
        self.cmd_p_u = 0.0
        self.label = 0.0  # P_a,i from the last command (the training label)
        self.waiting = False
        self.deadline: float | None = None
        self.center_alive = True
        self.act_topic = f"act/{gen}"
        self.steps_by_source: dict[str, int] = {"none": 0, "dpfl": 0, "cpfl": 0, "nn": 0}
        self.fallbacks = 0
        self.links = Links(scenario.network, scenario.seed)
        self._cmd_fates: dict[int, list[int]] = {}
        self.setpoint_known = False
        self.grid_query_at: float | None = None
        self.unready_steps = 0  # steps acted "none" after a restart, before delta* and the model were in

    # --- the global model -------------------------------------------------------------------

    def warm_up(self) -> None:
        if self.needs_model:
            policy.warm_up()

    def start(self, now):
        return self._ask_model(now) if self.needs_model else []

    def _ask_model(self, now) -> list[Out]:
        self.query_at = now + MODEL_QUERY_RETRY_S
        return [Out("fl/model", "get", {})]

    def on_message(self, topic, msg, now):
        if msg.kind == "sync" and self.needs_model and self.policy is None:
            return []  # not ready before the model is in place
        return super().on_message(topic, msg, now)

    def _on_model(self, msg) -> list[Out]:
        if self.policy is not None or self.spec is None:
            return []
        try:
            self.policy = LearnedPolicy(self.spec, msg.body["params"])
        except ValueError as exc:  # a model of another architecture: keep asking
            self.model_problem = str(exc)[:200]
            self.rejected += 1
            return []
        self.model_round = msg.body["round"]
        self.query_at = None
        return []

    # --- grid messages ----------------------------------------------------------------------

    def handle(self, topic, msg, now):
        if msg.kind == "fl_global" and topic == "fl/model" and msg.src == "aggregator":
            return self._on_model(msg)
        if msg.kind == "grid" and msg.src == "plant":
            return self._on_grid(msg)
        if msg.body.get("gen") != self.gen or msg.step is None:
            self.rejected += 1
            return []
        if msg.kind == "pmu":
            return self._on_pmu(msg, now)
        if msg.kind == "cmd" and msg.src == "center":
            return self._on_cmd(msg)
        if self.record and ((msg.kind == "pmu_block" and msg.src == "plant")
                            or (msg.kind == "cmd_block" and msg.src == "center")):
            return self._on_block(msg)
        self.rejected += 1
        return []

    def _on_block(self, msg) -> list[Out]:
        b = msg.body
        length = len(b["omega"]) if msg.kind == "pmu_block" else len(b["p_a"])
        other = self._blocks.get("cmd_block" if msg.kind == "pmu_block" else "pmu_block")
        if (msg.step <= self.k or (msg.kind == "pmu_block" and len(b["delta"]) != length)
                or (msg.kind == "cmd_block" and len(b["p_u"]) != length)
                or (other is not None and other.step == msg.step
                    and len(other.body["omega" if other.kind == "pmu_block" else "p_a"]) != length)):
            self.rejected += 1  # stale, or the halves of a block do not match
            return []
        self._blocks[msg.kind] = msg
        pmu, cmd = self._blocks.get("pmu_block"), self._blocks.get("cmd_block")
        if pmu is None or cmd is None or pmu.step != cmd.step:
            return []
        self._blocks.clear()
        for j, (delta, omega, p_a) in enumerate(zip(pmu.body["delta"].tolist(), pmu.body["omega"].tolist(),
                                                     cmd.body["p_a"].tolist())):
            self._sample(pmu.step + j, delta, omega)
            self.label = p_a
            self._record()
        return [Out(self.act_topic, "ack", {"gen": self.gen, "n": length}, pmu.step, pmu.step * self.dt)]

    def _on_pmu(self, msg, now) -> list[Out]:
        k = msg.step
        if k <= self.k:
            self.rejected += 1  # late or duplicate
            return []
        out = self._fallback() if self.waiting else []
        self._sample(k, msg.body["delta"], msg.body["omega"])
        if self.cmd_step == k:
            self._record()
        if k < self.k_act or self.mode == "none":
            return out + [self._act(0.0, "none")]
        if not self.setpoint_known or (self.mode == "nn" and self.policy is None):
            return out + self._unready(now)
        if self.mode == "dpfl":
            return out + [self._act(self._p_d(), "dpfl")]
        if self.mode == "nn":
            return out + [self._act(self._p_nn(), "nn")]
        if self.cmd_step == k:
            return out + [self._act(self.cmd_p_u, "cpfl")]
        if not self.center_alive or not self._cmd_on_time(k):
            return out + self._fallback()
        self.waiting = True
        self.deadline = now + self.command_deadline
        return out

    def _sample(self, k: int, delta: float, omega: float) -> None:
        """Take the PMU sample of step k: RoCoF by backward difference (0 after a gap), and
        delta* at the set-point step."""
        self.rocof = (omega - self.omega) / self.dt if k == self.k + 1 and self.k >= 0 else 0.0
        self.k, self.delta, self.omega = k, delta, omega
        if (k == 0 and self.setpoint == "pre_fault") or (k == self.k_act and self.setpoint == "activation"):
            self.delta_star = self.delta
            self.setpoint_known = True
        elif k < self.k_act and self.setpoint == "activation":
            self.setpoint_known = True  # delta* is set at activation, before which nothing is controlled

    def _unready(self, now) -> list[Out]:
        """Restarted mid-run without delta* or the model: ESS at 0 while asking for them."""
        self.unready_steps += 1
        out = [self._act(0.0, "none")]
        if not self.setpoint_known and (self.grid_query_at is None or now >= self.grid_query_at):
            self.grid_query_at = now + GRID_QUERY_RETRY_S
            out.append(Out("grid", "get", {}))
        return out

    def _on_grid(self, msg) -> list[Out]:
        """The plant's answer to ``get grid``: delta* in force (once it is fixed)."""
        if msg.step is None or (self.setpoint == "activation" and msg.step < self.k_act):
            return []
        if len(msg.body["delta_star"]) != self.n_gen:  # decoded without the run's generator count
            self.rejected += 1
            return []
        if not self.setpoint_known:
            self.delta_star = float(msg.body["delta_star"][self.index])
            self.setpoint_known = True
        return []

    def _cmd_on_time(self, k: int) -> bool:
        """Whether the command of step k arrives on time over the emulated ``center->Gi``
        link (its fate is looked up once per step, so the ledger counts it once)."""
        if self.links.emulator is None:
            return True
        copies = self._cmd_fates.get(k)
        if copies is None:
            copies = self._cmd_fates[k] = self.links.fate("center", self.gen, "cmd", k, k * self.dt)
            if len(self._cmd_fates) > 8:
                for old in [s for s in self._cmd_fates if s < k - 4]:
                    del self._cmd_fates[old]
        return bool(copies) and copies[0] == 0

    def _on_cmd(self, msg) -> list[Out]:
        if self.links.emulator is None or msg.step <= self.cmd_step:
            return self._take_cmd(msg)
        if not self._cmd_on_time(msg.step):
            return []  # lost or late on its emulated link (counted in the ledger)
        out = []
        for _ in self._cmd_fates[msg.step]:  # a duplicated command arrives twice (the second is rejected)
            out += self._take_cmd(msg)
        return out

    def _take_cmd(self, msg) -> list[Out]:
        if msg.step <= self.cmd_step:
            self.rejected += 1
            return []
        self.cmd_step, self.cmd_p_u, self.label = msg.step, msg.body["p_u"], msg.body["p_a"]
        if msg.step == self.k:
            self._record()
        if self.waiting and msg.step == self.k:
            return [self._act(self.cmd_p_u, "cpfl")]
        return []

    def _record(self) -> None:
        """Keep the sample of step k once both its PMU frame and its command are in."""
        k = self.k
        if self.record and k >= self.k_act and k > self._recorded:
            self._recorded = k
            self._rows.append((self.omega, self.delta - self.delta_star, self.rocof, k * self.dt, self.label))

    def dataset(self) -> LocalData:
        a = np.array(self._rows, dtype=np.float64).reshape(-1, 5)
        return LocalData(*(np.ascontiguousarray(a[:, j]) for j in range(5)))

    def on_peer(self, peer, alive, now):
        if peer != "center":
            return []
        self.center_alive = alive
        return self._fallback() if (not alive and self.waiting) else []

    def on_timer(self, now):
        out = []
        if self.query_at is not None and now >= self.query_at:
            out += self._ask_model(now)
        if self.waiting and now >= self.deadline:
            out += self._fallback()
        return out

    def next_deadline(self):
        times = [d for d in (self.query_at, self.deadline if self.waiting else None) if d is not None]
        return min(times) if times else None

    # --- control laws -------------------------------------------------------------------------

    def _p_d(self) -> float:
        return dpfl(self.omega, self.delta - self.delta_star, self.alpha, self.beta)

    def _p_nn(self) -> float:
        """The learned law ``P_u = -(Pa_hat - P_d)`` from the agent's own measurements."""
        dev = self.delta - self.delta_star
        p_a_hat = self.policy.p_a_hat(self.omega, dev, self.rocof, self.k * self.dt)
        return feedback_linearizing(p_a_hat, self.omega, dev, self.alpha, self.beta)

    def _fallback(self) -> list[Out]:
        self.fallbacks += 1
        if self.fallback == "nn" and self.policy is not None:
            return [self._act(self._p_nn(), "nn")]
        if self.fallback == "dpfl":
            return [self._act(self._p_d(), "dpfl")]
        return [self._act(0.0, "none")]

    def _act(self, p_u: float, source: str) -> Out:
        self.waiting = False
        self.deadline = None
        self.steps_by_source[source] += 1
        return Out(self.act_topic, "act", {"gen": self.gen, "p_u": p_u, "source": source}, self.k, self.k * self.dt)

    def stats(self) -> dict:
        return {"step": self.k, "mode": self.mode, "fallbacks": self.fallbacks, "rejected": self.rejected,
                "omega": self.omega, "rocof": self.rocof, "label_p_a": self.label, "model_round": self.model_round,
                "recorded": len(self._rows), "model_problem": self.model_problem, "unready_steps": self.unready_steps,
                **{f"steps_{s}": n for s, n in self.steps_by_source.items()}, **self.links.stats()}
