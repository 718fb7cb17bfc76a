"""``testbed bench plant`` runs as the README says."""

import re

from tests.support import run_cli


def test_bench_plant_times_the_loop_the_roles_and_the_command_in_one_run():
    r = run_cli("bench", "plant", "--repeats", "1", timeout=600)
    assert r.returncode == 0, r.stderr
    assert "x real time" in r.stdout
    roles = re.search(r"through the roles in one process: ([\d.]+) s = ([\d.]+)x the plant loop", r.stdout)
    command = re.search(r"testbed run command .*: ([\d.]+) s = ([\d.]+)x the plant loop", r.stdout)
    assert roles and command, r.stdout
    assert float(roles.group(2)) > 1 and float(command.group(1)) > float(roles.group(1))
