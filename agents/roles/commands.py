"""The center's commands to one ``cpfl`` agent: the last one taken (its step, the set-point
``p_u`` and the label ``p_a`` in pu), whether the agent is waiting for the open step's
command and until when (wall s), and the fate of each command on the emulated
``center->Gi`` link (``testbed.contracts.netem``: lost or late is not waited for).

The link's ledger counts the commands from activation on, the ones the agent waits for
(so each arrives before the plant can step on): like the plant's for the reference machine.
Before activation a command carries only a label, nobody waits for it, and one sent while the
agent's subscription is still on its way to the router at the start is never seen, so a
count of those would depend on the processes' start-up order."""

from __future__ import annotations

from fedgrid.testbed.contracts.names import CENTER
from fedgrid.testbed.contracts.netem import ON_TIME, Links
from fedgrid.testbed.contracts.scenario import Scenario


class CenterCommands:
    def __init__(self, gen: str, scenario: Scenario):
        self.gen, self.dt = gen, scenario.plant.dt
        self.deadline_s = scenario.runtime.command_deadline_s  # wall s a command is waited for
        self.step = -1
        self.p_u = 0.0
        self.label = 0.0  # P_a,i from the last command (the training label)
        self.waiting = False
        self.deadline: float | None = None
        self.center_alive = True  # a fresh agent starts with the run, the center ready (its token seen or not)
        self.center_seen = False  # the center's liveliness token seen by this process
        self.k_act = scenario.activation_step
        self.links = Links(scenario.network, scenario.seed)
        self._cmd_fates: dict[int, list[int]] = {}

    def arrivals(self, k: int) -> list[int] | tuple:
        """The copies of step k's command that arrive on time: one on a clean link, none if it
        is lost or late (its fate is looked up once per step, so the ledger counts it once)."""
        if self.links.emulator is None:
            return ON_TIME
        if k < self.k_act:  # not waited for: not counted
            copies = self.links.peek(CENTER, self.gen, "cmd", k, k * self.dt)
            return copies if copies and copies[0] == 0 else ()
        copies = self._cmd_fates.get(k)
        if copies is None:
            copies = self._cmd_fates[k] = self.links.fate(CENTER, self.gen, "cmd", k, k * self.dt)
            if len(self._cmd_fates) > 8:
                for old in [s for s in self._cmd_fates if s < k - 4]:
                    del self._cmd_fates[old]
        return copies if copies and copies[0] == 0 else ()
