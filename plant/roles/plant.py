"""The plant role: the clock master of the testbed, as a sans-IO state machine.

Step k: apply the grid events of t_k (publish ``grid`` when the breakers change), publish
the aligned PMU frames to the center (``pdc``) and each agent's own PMU frame, collect the
ESS set-point of every live agent (and the center's command for the reference machine when
it is under CPFL), then integrate to t_{k+1} with them held. The generators and the reference
come from the scenario (``scenario.generators``, ``scenario.reference``: G1..G10 and G1 on
IEEE 39); the reference machine has no agent: the plant actuates it itself.

- lockstep: the step ends when every expected action is in, or at the wall deadline; a
  missing action (dead per liveliness, or late) means ESS set-point 0, and an event. A peer
  that timed out is not waited for again until one of its actions arrives (a hung host costs
  one deadline, not one per step).
- realtime: the step ends at its wall slot ``t0 + (k+1) dt / speed``; an action that
  arrives late applies from the next step (each ESS holds its last set-point).

Emulated links (``scenario.network``): the PDC frame and the field wiring as the links
deliver them (``field_links``); a lost set-point is not waited for: that ESS gets set-point 0
for the step. The plant answers ``get grid`` with the breaker state and delta* in force, for
a center or agent that (re)starts mid-run.

The role composes its parts: the grid stepped from step to step (``stepper.GridStepper``,
the same code the block collection and the reference loop step it with), the clock
(``clocks``: lockstep or realtime), the links (``field_links``: clean or emulated), the
step's action intake (``intake``), the peers it waits for (``peers``) and the reference
machine's own control (``reference``).
"""

from __future__ import annotations

import numpy as np

from fedgrid.plant import laws
from fedgrid.plant.dynamics import rk4_step
from fedgrid.plant.energy_filter import filtered
from fedgrid.plant.limits import saturate, setpoint_bound, within_bounds
from fedgrid.plant.model import GridModel
from fedgrid.plant.modes import SOURCE_CODE, Source
from fedgrid.plant.roles.clocks import make_clock
from fedgrid.plant.roles.field_links import field_links
from fedgrid.plant.roles.intake import ActionIntake
from fedgrid.plant.roles.peers import Peers
from fedgrid.plant.roles.reference import ReferenceMachine
from fedgrid.plant.roles.stepper import GridStepper
from fedgrid.plant.simulator import Plant
from fedgrid.plant.trajectory import Trajectory
from fedgrid.testbed.contracts.names import AGGREGATOR, CENTER, PLANT, agent_role, gen_of
from fedgrid.testbed.contracts.protocol import Out, Role
from fedgrid.testbed.contracts.scenario import Scenario, check_model

SYNC_PERIOD_S = 0.05
REPEATS_NAMED = 256  # actions for steps a sender already answered before the plant calls it a flood


class PlantRole(Role):
    name = PLANT
    queryable = "grid"

    def __init__(self, scenario: Scenario, model: GridModel, clock: str | None = None,
                 peers: set[str] | None = None):
        super().__init__()
        self.scenario = scenario
        ps, rt = scenario.plant, scenario.runtime
        self.model = model
        check_model(scenario, model)
        self.index = {g: i for i, g in enumerate(scenario.generators)}  # the columns of every per-generator array
        self.agent_of = {g: agent_role(g) for g in scenario.agents}  # in the case's order
        self.agent_cols = np.array([self.index[g] for g in scenario.agents])
        self.reference = ReferenceMachine(scenario)  # no agent: the plant actuates it
        self.k_act = scenario.activation_step
        self.energy_filter = scenario.plant.energy_filter  # the reference machine's set-point filtered here
        self.subscriptions = ("ctl/ready/**", "act/*") + ((f"cmd/{self.reference.gen}",) if self.reference.commanded
                                                          else ())
        self.peers = Peers(set(peers) if peers is not None else {CENTER, AGGREGATOR, *self.agent_of.values()})
        self.clock = make_clock(clock or rt.clock, rt.step_deadline_s, len(scenario.generators), ps.dt, rt.speed)
        self.network = field_links(scenario)
        self.intake = ActionIntake(len(scenario.generators))
        self.grid = GridStepper(scenario, model, self.events)  # the grid from step to step (its events are ours)
        self.state = "syncing"
        self.setpoint_bound = setpoint_bound(model.machines.p_mech)  # pu (plant.limits)
        self.saturated: dict[str, int] = {}  # per generator: set-points beyond the bound, saturated
        self.answered: dict[str, int] = {}  # per generator: the latest step its agent sent an action for
        self.repeated: dict[str, int] = {}  # per generator: actions for a step it had answered already
        self.deadline: float | None = None
        self._warm_up()

    def _warm_up(self) -> None:
        """Run the integrator and the bounds' check once on a copy, so that loading their
        compiled code does not eat into the first step's deadline."""
        p = self.plant
        rk4_step(p.delta.copy(), p.omega.copy(), np.zeros_like(p.omega), p.c_mat, p.s_mat, p.p_mech, p.damping, p.inv_m,
                 p.dt)
        within_bounds(p.delta, p.omega)

    @property
    def plant(self) -> Plant:
        """The simulated grid (``grid.plant``)."""
        return self.grid.plant

    @property
    def trajectory(self) -> Trajectory:
        return self.grid.trajectory

    @property
    def stepping(self) -> bool:
        return self.state in ("stepping", "done")

    def outputs(self) -> dict:
        """The trajectory and how the phase ended (``rundir.write_role_outputs``)."""
        return {"trajectory": self.trajectory,
                "result": {"status": self.state, "reason": self.failure, "ended": self.grid.ended, "steps": self.plant.k,
                           "rejected_role": self.rejected, "repeated_actions": dict(self.repeated)}}

    @property
    def alive(self) -> set[str]:
        """The peers that count as alive now (``peers``)."""
        return self.peers.alive

    def answer(self, topic: str) -> list[Out]:
        """``get grid``: the breaker state and delta* in force now."""
        return [Out("grid", "grid", self.grid.grid_body(), step=self.plant.k, t=self.plant.t)]

    # --- life cycle ---------------------------------------------------------------------------

    def start(self, now: float) -> list[Out]:
        self.peers.ready_by = now + self.scenario.runtime.start_timeout_s
        self.deadline = now + SYNC_PERIOD_S
        return [Out("ctl/sync", "sync", {})]

    def next_deadline(self) -> float | None:
        return None if self.done else self.deadline

    def on_timer(self, now: float) -> list[Out]:
        if self.done or self.deadline is None or now < self.deadline:
            return []
        if self.state == "syncing":
            if now >= self.peers.ready_by:
                missing = ", ".join(self.peers.not_ready())
                return self._fail(f"not ready within {self.scenario.runtime.start_timeout_s:g} s: {missing}")
            self.deadline = now + SYNC_PERIOD_S
            return [Out("ctl/sync", "sync", {})]
        wait, ref = self.scenario.runtime.step_deadline_s, self.reference.gen
        for gen in self.clock.overdue(self.intake, self.index.__getitem__):
            if gen == ref:  # the center's command for the reference is late: it falls back
                self._ref_fallback()
                self.events.append(self._event("action_timeout", f"no command for {gen} within {wait:g} s: "
                                               f"{gen} uses its fallback until the center answers again", gen=gen))
            else:
                self._missing(gen, "action_timeout", f"no action from {gen} within {wait:g} s: "
                              "ESS set-point 0 until it answers again")
            self.intake.unresponsive.add(gen)
        return self._finish_step(now)

    def _fail(self, reason: str) -> list[Out]:
        self.failure = reason
        self.done = True
        self.state = "failed"
        return [Out("ctl/end", "end", {"reason": reason})]

    # --- messages -----------------------------------------------------------------------------

    def on_message(self, topic, msg, now):
        if self.peers.spoke(msg.src):  # the delivery checked that ``src`` owns the topic
            self.events.append(self._event("peer_back", f"{msg.src} is back (liveliness, then its own {msg.kind})",
                                           peer=msg.src))
        if msg.kind == "ready":
            return self._on_ready(msg.src, now)
        return super().on_message(topic, msg, now)

    def _on_ready(self, role: str, now: float) -> list[Out]:
        if not self.peers.on_ready(role):
            self.rejected += 1
            return []
        if self.state == "syncing" and self.peers.all_ready():
            self.state = "stepping"
            self.clock.start(now)
            self.events.append(self._event("start", "every process ready: stepping"))
            out = self._begin_step(now)
            return out + self._finish_step(now) if self.clock.complete(self.intake) else out
        return []

    def handle(self, topic, msg, now):
        gen = msg.body.get("gen")
        if self.state != "stepping" or topic[4:] != gen:  # act/<Gi> or cmd/<Gi>
            self.rejected += 1
            return []
        if gen in self.intake.lost_here and msg.step == self.plant.k:
            return []  # lost on its emulated link: counted there, not waited for
        if msg.kind == "cmd":  # the center's command for the reference machine
            if gen != self.reference.gen or not self.reference.commanded:
                self.rejected += 1
                return []
            source = self.reference.law.name if msg.step is not None and msg.step >= self.k_act else Source.NONE
            return self._on_action(gen, msg.step, msg.body["p_u"], source, now)
        if msg.kind == "act" and gen in self.agent_of:  # act/<gen> is its agent's (the delivery checked)
            return self._on_action(gen, msg.step, msg.body["p_u"], msg.body["source"], now)
        self.rejected += 1
        return []

    def _on_action(self, gen: str, step: int | None, p_u: float, source: str, now: float) -> list[Out]:
        i, k, intake = self.index[gen], self.plant.k, self.intake
        bounded = saturate(p_u, self.setpoint_bound)
        if bounded != p_u:  # a lie, or a bug: no storage beside one machine delivers that (plant.limits)
            n = self.saturated[gen] = self.saturated.get(gen, 0) + 1
            if n == 1:
                self.events.append(self._event("setpoint_saturated", f"{gen}'s set-point {p_u:.4g} pu saturated to "
                                               f"{bounded:.4g} pu (the plant's bound; counted from here on)", gen=gen))
            p_u = bounded
        if step is not None:
            if step <= self.answered.get(gen, -1):  # honest agents answer each step once (twice across a restart)
                n = self.repeated[gen] = self.repeated.get(gen, 0) + 1
                if n == REPEATS_NAMED or n > REPEATS_NAMED and len(str(n)) > len(str(n - 1)):  # then 1000, 10000...
                    self._flood(f"act/{gen}", f"{n} actions for steps it had answered already")
            else:
                self.answered[gen] = step
        if self.clock.take_early(intake, gen, i, step, k, p_u, SOURCE_CODE[source]):
            return []
        if step != k or gen not in intake.pending:
            intake.late_actions += 1  # stale, duplicate or unexpected: the step it was for is over
            if gen in intake.unresponsive:  # it is back: wait for it again from the next step
                intake.unresponsive.discard(gen)
                self.events.append(self._event("peer_back", f"{gen} answers again", gen=gen))
            return []
        intake.set(i, p_u, SOURCE_CODE[source])
        intake.pending.discard(gen)
        return self._finish_step(now) if not intake.pending else []

    def flooded(self, topic: str, dropped: int, total: int, now: float) -> list[Out]:
        """A flood on ``topic``: named in an event the first time and at every 10x more dropped."""
        first = total == dropped
        if first or len(str(total)) > len(str(total - dropped)):
            self._flood(topic, f"{total} messages dropped so far (more waiting than an honest sender ever has); "
                        "the others are served in turn")
        return super().flooded(topic, dropped, total, now)

    def _flood(self, topic: str, what: str) -> None:
        owner = next((name for g, name in self.agent_of.items() if topic == f"act/{g}"), topic)
        self.events.append(self._event("flood", f"{owner} floods {topic}: {what}", peer=owner))

    def on_peer(self, peer: str, alive: bool, now: float) -> list[Out]:
        if not self.peers.token(peer, alive):
            return []
        self.events.append(self._event("peer_lost", f"{peer} is gone (liveliness)", peer=peer))
        if self.state != "stepping":
            return []
        ref, intake = self.reference, self.intake
        gen = ref.gen if peer == CENTER and ref.commanded else gen_of(peer)
        if gen in intake.pending:
            if gen == ref.gen:
                self._ref_fallback()
            else:
                self._missing(gen, None, None)
            intake.pending.discard(gen)
            if self.clock.complete(intake):
                return self._finish_step(now)
        if gen_of(peer) is not None:
            self.clock.forget(self.index[gen])
        return []

    # --- the step -----------------------------------------------------------------------------

    def _begin_step(self, now: float) -> list[Out]:
        plant, k, intake = self.plant, self.plant.k, self.intake
        out: list[Out] = []
        switched = self.grid.open()
        t = plant.t
        if switched:
            out.append(Out("grid", "grid", self.grid.grid_body(), step=k, t=t))
        for kind, what in self.network.fault_events.get(k, ()):
            self.events.append(self._event(kind, what))
        topo = self.grid.topo_version
        alive, unresponsive = self.alive, intake.unresponsive
        intake.open()
        intake.pending = {g for g, name in self.agent_of.items() if name in alive and g not in unresponsive}
        out.append(self.network.pdc(plant, k, t, topo))
        no_pmu, act_lost = self.network.field(intake.pending, self.agent_of, k, t)
        intake.pending -= no_pmu | act_lost
        intake.lost_here |= act_lost
        delta, omega = plant.delta.tolist(), plant.omega.tolist()
        for g, i in zip(self.agent_of, self.agent_cols.tolist()):
            if g not in no_pmu:
                out.append(Out(f"pmu/{g}", "pmu", {"gen": g, "delta": delta[i], "omega": omega[i], "topo": topo},
                               step=k, t=t))
        if len(intake.pending) < len(self.agent_of):
            for g in self.agent_of:
                if g not in intake.pending:
                    self._missing(g, None, None)
        self._ref_local()
        self.deadline = self.clock.deadline(k, now)
        return out

    def _ref_local(self) -> None:
        """The reference machine's set-point: awaited from the center (cpfl with a live,
        responsive center whose command is not lost) or computed here."""
        ref, k, intake = self.reference, self.plant.k, self.intake
        cmd_lost = ref.commanded and k >= self.k_act and self.network.cmd_lost(ref.gen, k, self.plant.t)
        if cmd_lost:
            intake.lost_here.add(ref.gen)
        if ref.commanded and CENTER in self.alive and ref.gen not in intake.unresponsive and not cmd_lost:
            intake.pending.add(ref.gen)  # waited for every step, so that the center keeps the lockstep too
        else:
            self._ref_fallback()

    def _ref_fallback(self) -> None:
        """The reference's set-point as the plant computes it (its mode, or its fallback)."""
        i, p = self.reference.i, self.plant
        ref = self.grid.reference
        self.intake.set(i, *self.reference.local(p.k, ref.omega_dev(p.omega[i]), p.delta[i] - ref.delta_ref[i]))

    def _missing(self, gen: str, kind: str | None, what: str | None) -> None:
        self.intake.missing(self.index[gen])
        if kind is not None:
            self.events.append(self._event(kind, what, gen=gen))

    def _finish_step(self, now: float) -> list[Out]:
        """Close step k, integrate, open k + 1; repeated (a loop, not recursion) while nobody
        has to be waited for, e.g. when every agent is gone."""
        out: list[Out] = []
        intake, ref = self.intake, self.reference
        while True:
            k = self.plant.k
            ref_held = ref.commanded and CENTER in self.alive and k >= self.k_act
            self.clock.settle(intake, self.agent_cols, ref.i if ref_held else None)
            intake.pending = set()
            if self.energy_filter and k >= self.k_act:  # the reference machine's set-point, at the plant (agents filter theirs)
                i = ref.i
                intake.p_u[i] = filtered(float(intake.p_u[i]), float(self.plant.omega[i]), self.scenario.plant.alpha)
            if not self.grid.close(intake.p_u, intake.src):  # the horizon, or the state left the model's bounds
                self.done, self.state, self.deadline = True, "done", None
                reason = "horizon reached" if self.grid.ended is None else f"diverged: {self.grid.ended}"[:200]
                return out + [Out("ctl/end", "end", {"reason": reason})]
            out += self._begin_step(now)
            if not self.clock.complete(intake):
                return out
            if any(self.agent_of.get(g, CENTER) in self.alive for g in intake.unresponsive):
                self.deadline = now  # hung, not gone: let the shell read its inbox (it may be back) every step
                return out

    # --- helpers ------------------------------------------------------------------------------

    def _event(self, kind: str, what: str, **extra):
        return self.grid.event(kind, what, **extra)

    def snapshot(self) -> dict:
        """Per generator, for observers (the monitor): omega (rad/s), delta - delta* (rad), the
        last set-point P_u (pu) and its source, and the state of its WAN link."""
        p, k = self.plant, max(self.plant.k - 1, 0)
        tr = self.trajectory
        out = {}
        for i, g in enumerate(self.scenario.generators):
            out[f"w:{g}"] = float(p.omega[i])
            out[f"dev:{g}"] = float(p.delta[i] - self.grid.reference.delta_ref[i])
            out[f"pu:{g}"] = float(tr.p_u[k, i])
            out[f"src:{g}"] = laws.source_name(tr.source[k, i])
            out[f"wan:{g}"] = self.network.wan_state(g, p.t)
        return out

    def stats(self) -> dict:
        intake = self.intake
        return {"state": self.state, "step": self.plant.k, "t": self.plant.t, "horizon": self.scenario.plant.horizon,
                "reference": self.reference.gen,
                "missing_actions": intake.missing_actions, "late_actions": intake.late_actions,
                "saturated_actions": sum(self.saturated.values()), "repeated_actions": dict(self.repeated),
                "rejected": self.rejected, **self.network.links.stats(), **self.snapshot()}
