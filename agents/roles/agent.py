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
for delta* (``get grid``) and sets its ESS to 0 (``none``) until it has delta* and, if it
needs one, the model.

With ``record=True`` (the training run) it keeps its own samples from activation on: its
PMU (omega, delta - delta*), the RoCoF from its consecutive PMU samples, t, and the label
``P_a,i`` of the center's command for the same step. Nothing else reaches it. In a block
collection the same samples arrive as its own ``pmu_block`` and ``cmd_block`` of a range
of steps; it records them and acknowledges the block to the plant (``ack``).

The role composes its parts: its own PMU (``own_pmu``), the center's commands
(``commands``), the global model (``model_fetch``) and the recording (``recording``); the
control laws are the registry's (``plant.laws``): the deployed one, the fallback and ``none``.
"""

from __future__ import annotations

from fedgrid.agents import attacks, policy
from fedgrid.agents.features import LocalData
from fedgrid.agents.roles.commands import CenterCommands
from fedgrid.agents.roles.model_fetch import ModelFetch
from fedgrid.agents.roles.own_pmu import OwnPmu
from fedgrid.agents.roles.recording import Recording
from fedgrid.plant import laws
from fedgrid.plant.energy_filter import filtered
from fedgrid.plant.laws import ControlLaw, LocalInputs
from fedgrid.plant.modes import Mode, Source
from fedgrid.testbed.contracts.adversaries import MEASUREMENT, SETPOINT, of_stage
from fedgrid.testbed.contracts.names import CENTER, agent_role
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.scenario import Scenario

GRID_QUERY_RETRY_S = 0.5  # wall s between asks for delta* after a restart


class AgentRole(Role):
    def __init__(self, gen: str, scenario: Scenario, record: bool = False):
        super().__init__()
        self.gen = gen
        self.name = agent_role(gen)
        ps, rt = scenario.plant, scenario.runtime
        self.law = laws.resolve(scenario.deployment[gen])  # the deployed law (plant.laws)
        self.mode = self.law.name
        self.fallback = laws.resolve(rt.fallback)
        self.commanded = self.law.computed_by == "center"  # its set-point is the center's command
        self.subscriptions = ("ctl/sync", "ctl/end", f"pmu/{gen}") + ((f"cmd/{gen}",) if self.commanded or record
                                                                       else ())
        self.alpha, self.beta = ps.alpha, ps.beta
        self.energy_filter = ps.energy_filter  # plant.energy_filter: no set-point that pumps energy into the swing
        self.filtered = 0  # steps whose set-point the filter replaced
        self.needs_model = self.law.needs_model or (self.commanded and self.fallback.needs_model)
        self.model = ModelFetch(scenario, gen)
        self.pmu = OwnPmu(gen, scenario)
        self.commands = CenterCommands(gen, scenario)
        self.recording = Recording(record, scenario.activation_step, ps.dt)
        self.act_topic = f"act/{gen}"
        self.steps_by_source: dict[str, int] = {s: 0 for s in (Source.NONE, Source.DPFL, Source.CPFL, Source.NN,
                                                               self.law.name, self.fallback.name)}
        self.fallbacks = 0
        self.grid_query_at: float | None = None
        self.unready_steps = 0  # steps acted none after a restart, before delta* and the model were in
        # a compromised host (scenario.adversaries): false data on its own PMU, a false set-point
        own_pmu = tuple(a for a in of_stage(scenario.adversaries, MEASUREMENT, gen) if a.target == "local_pmu")
        self.fdi = attacks.Measurements(own_pmu, scenario.seed, self.pmu.index, ps.dt) if own_pmu else None
        self.setpoint_attacks = of_stage(scenario.adversaries, SETPOINT, gen)
        self.seed = scenario.seed
        self.lies = 0  # set-points sent false

    # --- the global model -------------------------------------------------------------------

    def warm_up(self) -> None:
        if self.needs_model:
            policy.warm_up()

    def start(self, now):
        return self.model.ask(now) if self.needs_model else []

    def on_message(self, topic, msg, now):
        if msg.kind == "sync" and self.needs_model and self.model.policy is None:
            return []  # not ready before the model is in place
        outs = super().on_message(topic, msg, now)
        return self._lie(outs) if self.setpoint_attacks and outs else outs

    def _lie(self, outs: list[Out]) -> list[Out]:
        """A compromised agent's set-point attack on the actions it sends (agents.attacks)."""
        out = []
        for o in outs:
            adv = next((a for a in self.setpoint_attacks if a.active_at(o.t)), None) if o.kind == "act" else None
            if adv is None:
                out.append(o)
                continue
            self.lies += 1
            cls = attacks.attack_of(adv)
            gen = attacks.rng(self.seed, self.pmu.index, o.step, adv.attack) if cls.draws else None
            out.append(o._replace(body={**o.body, "p_u": attacks.setpoint(adv, o.body["p_u"], gen)}))
            copies = cls.copies(dict(adv.params))
            if copies:  # stale copies (a flood): the step before, which the plant has closed
                out += [o._replace(step=max(o.step - 1, 0))] * copies
        return out

    def _on_model(self, msg) -> list[Out]:
        if self.model.policy is not None or self.model.spec is None:
            return []
        if not self.model.take(msg.body):
            self.rejected += 1  # a model of another architecture: keep asking
        elif "assign" in msg.body:  # a per-client set: say which entry it runs
            self.notes.append(f"{self.gen} {self.model.describe()}")
        return []

    # --- grid messages ----------------------------------------------------------------------

    def handle(self, topic, msg, now):
        # every kind comes from its topic's one sender (the delivery checked it): fl/model the
        # aggregator's, grid and pmu the plant's, cmd the center's
        if msg.kind == "fl_global":
            return self._on_model(msg)
        if msg.kind == "grid":
            return self._on_grid(msg)
        if msg.body.get("gen") != self.gen or msg.step is None:
            self.rejected += 1
            return []
        if msg.kind == "pmu":
            return self._on_pmu(msg, now)
        if msg.kind == "cmd":
            return self._on_cmd(msg)
        if self.recording.enabled and msg.kind in ("pmu_block", "cmd_block"):
            return self._on_block(msg)
        self.rejected += 1
        return []

    def _on_block(self, msg) -> list[Out]:
        b, blocks = msg.body, self.recording.blocks
        length = len(b["omega"]) if msg.kind == "pmu_block" else len(b["p_a"])
        other = blocks.get("cmd_block" if msg.kind == "pmu_block" else "pmu_block")
        if (msg.step <= self.pmu.k or (msg.kind == "pmu_block" and len(b["delta"]) != length)
                or (msg.kind == "cmd_block" and len(b["p_u"]) != length)
                or (other is not None and other.step == msg.step
                    and len(other.body["omega" if other.kind == "pmu_block" else "p_a"]) != length)):
            self.rejected += 1  # stale, or the halves of a block do not match
            return []
        blocks[msg.kind] = msg
        pmu, cmd = blocks.get("pmu_block"), blocks.get("cmd_block")
        if pmu is None or cmd is None or pmu.step != cmd.step:
            return []
        blocks.clear()
        for j, (delta, omega, p_a) in enumerate(zip(pmu.body["delta"].tolist(), pmu.body["omega"].tolist(),
                                                     cmd.body["p_a"].tolist())):
            self.pmu.take(pmu.step + j, delta, omega)
            self.commands.label = p_a
            self.recording.keep(self.pmu, p_a)
        return [Out(self.act_topic, "ack", {"gen": self.gen, "n": length}, pmu.step, pmu.step * self.pmu.dt)]

    def _on_pmu(self, msg, now) -> list[Out]:
        k, c = msg.step, self.commands
        if k <= self.pmu.k:
            self.rejected += 1  # late or duplicate
            return []
        out = self._fallback() if c.waiting else []
        delta, omega = msg.body["delta"], msg.body["omega"]
        if self.fdi is not None:  # the host lies to its own controller
            delta, omega = self.fdi.take(k, k * self.pmu.dt, delta, omega)
        self.pmu.take(k, delta, omega)
        if c.step == k:
            self.recording.keep(self.pmu, c.label)
        if k < self.pmu.k_act or self.mode == Mode.NONE:
            return out + [self._act_under(NO_CONTROL)]
        if not self.pmu.setpoint_known or (self.law.needs_model and self.model.policy is None):
            return out + self._unready(now)
        if not self.commanded:
            return out + [self._act_under(self.law)]
        if c.step == k:
            return out + [self._act(c.p_u, self.mode)]
        if not c.center_alive or not c.arrivals(k):
            return out + self._fallback()
        c.waiting = True
        c.deadline = now + c.deadline_s
        return out

    def _unready(self, now) -> list[Out]:
        """Restarted mid-run without delta* or the model: ESS at 0 while asking for them. A
        restarted agent counts the center alive only once it has seen its token (a center gone
        before the restart is never seen to go: waiting for its commands would hold every step
        for the command deadline)."""
        if self.unready_steps == 0 and not self.commands.center_seen:
            self.commands.center_alive = False
        self.unready_steps += 1
        out = [self._act_under(NO_CONTROL)]
        if not self.pmu.setpoint_known and (self.grid_query_at is None or now >= self.grid_query_at):
            self.grid_query_at = now + GRID_QUERY_RETRY_S
            out.append(Out("grid", "get", {}))
        return out

    def _on_grid(self, msg) -> list[Out]:
        """The plant's answer to ``get grid``: delta* in force (once it is fixed)."""
        if not self.pmu.star_fixed_at(msg.step):
            return []
        if len(msg.body["delta_star"]) != self.pmu.n_gen:  # decoded without the run's generator count
            self.rejected += 1
            return []
        self.pmu.learn_star(float(msg.body["delta_star"][self.pmu.index]), msg.step)
        return []

    def _on_cmd(self, msg) -> list[Out]:
        if msg.step <= self.commands.step:
            return self._take_cmd(msg)  # rejected there
        out = []
        for _ in self.commands.arrivals(msg.step):  # none if lost or late on its emulated link (counted in the
            out += self._take_cmd(msg)  # ledger); a duplicated command arrives twice (the second is rejected)
        return out

    def _take_cmd(self, msg) -> list[Out]:
        c = self.commands
        if msg.step <= c.step:
            self.rejected += 1
            return []
        c.step, c.p_u, c.label = msg.step, msg.body["p_u"], msg.body["p_a"]
        if msg.step == self.pmu.k:
            self.recording.keep(self.pmu, c.label)
        if c.waiting and msg.step == self.pmu.k:
            return [self._act(c.p_u, self.mode)]
        return []

    def dataset(self) -> LocalData:
        return self.recording.dataset()

    def outputs(self) -> dict:
        """A recording agent's samples (``training_data``), {} otherwise."""
        return {"training_data": self.dataset()} if self.recording.enabled else {}

    def on_peer(self, peer, alive, now):
        if peer != CENTER:
            return []
        self.commands.center_alive = alive
        self.commands.center_seen |= alive
        return self._fallback() if (not alive and self.commands.waiting) else []

    def on_timer(self, now):
        out = []
        if self.model.query_at is not None and now >= self.model.query_at:
            out += self.model.ask(now)
        if self.commands.waiting and now >= self.commands.deadline:
            out += self._fallback()
        return out

    def next_deadline(self):
        c = self.commands
        times = [d for d in (self.model.query_at, c.deadline if c.waiting else None) if d is not None]
        return min(times) if times else None

    # --- control laws -------------------------------------------------------------------------

    def _fallback(self) -> list[Out]:
        self.fallbacks += 1
        usable = not self.fallback.needs_model or self.model.policy is not None  # nn without a model: none
        return [self._act_under(self.fallback if usable else NO_CONTROL)]

    def _act_under(self, law: type[ControlLaw]) -> Out:
        """Act with a local law (``local`` of the agent's own deviations, its model if any)."""
        pmu = self.pmu
        x = LocalInputs(pmu.omega_dev, pmu.dev, pmu.rocof, pmu.k * pmu.dt, self.alpha, self.beta, self.model.policy)
        return self._act(law.local(x), law.name)

    def _act(self, p_u: float, source: str) -> Out:
        c, k = self.commands, self.pmu.k
        c.waiting = False
        c.deadline = None
        self.steps_by_source[source] += 1
        if self.energy_filter and k >= self.pmu.k_act:
            kept, p_u = p_u, filtered(p_u, self.pmu.omega, self.alpha)
            self.filtered += p_u != kept
        return Out(self.act_topic, "act", {"gen": self.gen, "p_u": p_u, "source": source}, k, k * self.pmu.dt)

    def stats(self) -> dict:
        pmu = self.pmu
        return {"step": pmu.k, "mode": str(self.mode), "fallbacks": self.fallbacks, "rejected": self.rejected,
                "omega": pmu.omega, "rocof": pmu.rocof, "label_p_a": self.commands.label,
                "model_round": self.model.round, "model_entry": self.model.entry, "recorded": len(self.recording.rows),
                "model_problem": self.model.model_problem, "unready_steps": self.unready_steps,
                "lies": self.lies, "filtered": self.filtered, "false_frames": self.fdi.lied if self.fdi is not None else 0,
                **{f"steps_{s}": n for s, n in self.steps_by_source.items()}, **self.commands.links.stats()}


NO_CONTROL = laws.LAWS[Mode.NONE]
