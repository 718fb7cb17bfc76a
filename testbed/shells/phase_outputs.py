"""What a role leaves in the run directory, written the same way by both shells.

The Zenoh shell (``node``) calls these for the one role of its process, the in-process
shell (``runs.pipeline``) for every role of the phase; the files are the same either way:

- the events a role emits (the plant, the aggregator): appended to
  ``rundir.role_events_file(out, phase, role)`` as they are emitted (``RoleEvents``), so a
  role killed mid-phase keeps what it emitted and a resumed aggregator adds to it;
- at the end of the phase (``write_role_outputs``): the plant's ``trajectory.npz`` and
  ``plant_result.json`` in the phase's directory (``training/`` in collect), a recording
  agent's ``training/data/<Gi>.npz``.
"""

from __future__ import annotations

from pathlib import Path

from fedgrid.agents.features import LocalData
from fedgrid.testbed.contracts.events import Event
from fedgrid.testbed.contracts.names import PLANT, Phase, gen_of
from fedgrid.testbed.contracts.protocol import Role
from fedgrid.testbed.contracts.rundir import (
    append_events,
    phase_dir,
    role_events_file,
    write_plant_result,
    write_trajectory,
)
from fedgrid.testbed.shells.phase_roles import data_path


class RoleEvents:
    """The events of one role in one phase, recorded as they are emitted (``take``). Without
    a run directory (``out`` None) nothing is written; ``take`` still hands out the new
    events (for the shell to publish). ``resume``: add to what an earlier process of the
    role recorded (the aggregator's ``--resume``); otherwise that is removed."""

    def __init__(self, out: Path | None, phase: str, role: str, resume: bool = False):
        self.file = role_events_file(out, phase, role) if out is not None else None
        self.taken = 0
        if self.file is not None and not resume:
            self.file.unlink(missing_ok=True)

    def take(self, role: Role) -> list[Event]:
        """The events ``role`` emitted since the last call, recorded."""
        events = getattr(role, "events", None)
        if not events or len(events) <= self.taken:
            return []
        new, self.taken = events[self.taken:], len(events)
        if self.file is not None:
            append_events(self.file, new)
        return new


def write_role_outputs(out: Path, phase: str, role: Role, started_wall: float | None = None,
                       rejected_wire: dict[str, int] | None = None) -> LocalData | None:
    """The end-of-phase files of ``role``. The plant's ``plant_result.json`` has the
    shell's ``started_wall`` (epoch s when it began stepping; None in one process) and
    ``rejected_wire`` (messages the decoder refused, by reason). Returns a recording agent's
    data (the in-process train phase takes it from here), else None."""
    if role.name == PLANT:
        where = phase_dir(out, phase)
        write_trajectory(where, role.trajectory)
        write_plant_result(where, {"status": role.state, "reason": role.failure, "ended": role.ended,
                                   "steps": role.plant.k,
                                   "started_wall": started_wall, "rejected_wire": dict(rejected_wire or {}),
                                   "rejected_role": role.rejected, "repeated_actions": dict(role.repeated)})
        return None
    if phase == Phase.COLLECT and gen_of(role.name) is not None:
        data = role.dataset()
        data.save(data_path(out, role.gen))
        return data
    return None
