"""Helpers shared by the tests (fixtures live in conftest.py): ``scenarios`` builds every
scenario the tests run, ``processes`` starts, watches and stops processes, ``files`` reads
outputs. Everything is importable from ``tests.support``."""

from tests.support.files import png_size, run_and_up
from tests.support.processes import (
    assert_group_gone,
    cli_exe,
    cpu_hogs,
    freezer_or_skip,
    pid_alive,
    port_of,
    processes,
    run_cli,
    run_in_pty,
    session_as,
    session_members,
    start_up,
    stop_with_sigint,
    stopped_at_exit,
    wait_for,
    wait_for_plant_step,
)
from tests.support.scenarios import (
    LONG_RUNS,
    ROOT,
    SCENARIOS,
    SMALL_FEDERATION,
    SMALL_TRAINING,
    assert_same_results,
    few_clients,
    shipped,
    short_training,
    small_run,
    write_long_set,
    write_mixed_set,
    write_scenario,
)

__all__ = [
    "run_and_up", "LONG_RUNS", "ROOT", "SCENARIOS", "SMALL_FEDERATION", "SMALL_TRAINING", "assert_group_gone", "assert_same_results",
    "cli_exe", "cpu_hogs", "few_clients", "freezer_or_skip", "pid_alive", "png_size", "port_of", "processes", "run_cli",
    "run_in_pty", "session_as", "session_members", "shipped", "short_training", "small_run", "start_up",
    "stop_with_sigint", "stopped_at_exit", "wait_for", "wait_for_plant_step", "write_long_set", "write_mixed_set",
    "write_scenario",
]
