"""The agent role of generator Gi (sans-IO): picks the control source each step.

On the PMU frame of step k it acts at once for ``dpfl`` and ``none`` (and before activation);
for ``cpfl`` it uses the center's command for step k when it arrives. If the center is gone
(liveliness) or its command is later than ``command_deadline_s``, it falls back to the
scenario's ``runtime.fallback`` for that step.
"""

from __future__ import annotations

from plant.laws import dpfl
from plant.trajectory import step_index
from testbed.protocol import Out, Role
from testbed.scenario import Scenario


class AgentRole(Role):
    def __init__(self, gen: str, scenario: Scenario):
        super().__init__()
        self.gen = gen
        self.name = f"agent/{gen}"
        ps, rt = scenario.plant, scenario.runtime
        self.mode = scenario.deployment[gen]
        self.subscriptions = ("ctl/sync", "ctl/end", f"pmu/{gen}") + ((f"cmd/{gen}",) if self.mode == "cpfl" else ())
        self.fallback = rt.fallback
        self.command_deadline = rt.command_deadline_s
        self.alpha, self.beta, self.dt = ps.alpha, ps.beta, ps.dt
        self.k_act = step_index(scenario.activation_time, ps.dt)
        self.setpoint = ps.setpoint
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
        self.steps_by_source: dict[str, int] = {"none": 0, "dpfl": 0, "cpfl": 0}
        self.fallbacks = 0

    def handle(self, topic, msg, now):
        if msg.body.get("gen") != self.gen or msg.step is None:
            self.rejected += 1
            return []
        if msg.kind == "pmu":
            return self._on_pmu(msg, now)
        if msg.kind == "cmd" and msg.src == "center":
            return self._on_cmd(msg)
        self.rejected += 1
        return []

    def _on_pmu(self, msg, now) -> list[Out]:
        k = msg.step
        if k <= self.k:
            self.rejected += 1  # late or duplicate
            return []
        out = self._fallback() if self.waiting else []
        omega = msg.body["omega"]
        self.rocof = (omega - self.omega) / self.dt if k == self.k + 1 and self.k >= 0 else 0.0
        self.k, self.delta, self.omega = k, msg.body["delta"], omega
        if (k == 0 and self.setpoint == "pre_fault") or (k == self.k_act and self.setpoint == "activation"):
            self.delta_star = self.delta
        if k < self.k_act or self.mode == "none":
            return out + [self._act(0.0, "none")]
        if self.mode == "dpfl":
            return out + [self._act(self._p_d(), "dpfl")]
        if self.cmd_step == k:
            return out + [self._act(self.cmd_p_u, "cpfl")]
        if not self.center_alive:
            return out + self._fallback()
        self.waiting = True
        self.deadline = now + self.command_deadline
        return out

    def _on_cmd(self, msg) -> list[Out]:
        if msg.step <= self.cmd_step:
            self.rejected += 1
            return []
        self.cmd_step, self.cmd_p_u, self.label = msg.step, msg.body["p_u"], msg.body["p_a"]
        if self.waiting and msg.step == self.k:
            return [self._act(self.cmd_p_u, "cpfl")]
        return []

    def on_peer(self, peer, alive, now):
        if peer != "center":
            return []
        self.center_alive = alive
        return self._fallback() if (not alive and self.waiting) else []

    def on_timer(self, now):
        if self.waiting and now >= self.deadline:
            return self._fallback()
        return []

    def next_deadline(self):
        return self.deadline if self.waiting else None

    def _p_d(self) -> float:
        return dpfl(self.omega, self.delta - self.delta_star, self.alpha, self.beta)

    def _fallback(self) -> list[Out]:
        self.fallbacks += 1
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
                "omega": self.omega, "rocof": self.rocof, "label_p_a": self.label,
                **{f"steps_{s}": n for s, n in self.steps_by_source.items()}}
