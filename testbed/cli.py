"""The ``testbed`` command line."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


def _fmt(x, digits=2) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def cmd_validate(args) -> int:
    from testbed.scenario import ScenarioError, load_scenario

    status = EXIT_OK
    for path in args.files:
        try:
            load_scenario(path)
            print(f"{path}: ok")
        except ScenarioError as exc:
            print(str(exc), file=sys.stderr)
            status = EXIT_USAGE
    return status


def summary_table(name: str, metrics: dict) -> Table:
    table = Table(title=f"{name}: metrics over [0, {metrics['window_s']:g}] s")
    for col in ("gen", "nadir rad/s", "stability s", "DF %", "hops"):
        table.add_column(col, justify="right")
    for g, m in metrics["generators"].items():
        table.add_row(g, _fmt(m["nadir"]), _fmt(m["stability_time_s"], 1), _fmt(m["df_percent"], 1), _fmt(m["hops"]))
    return table


def summary_lines(metrics: dict) -> list[str]:
    return [
        f"average stability time G2..G10: {_fmt(metrics['average_stability_time_s'], 1)} s "
        f"(stabilized: {'yes' if metrics['stabilized'] else 'no'})",
        f"max angle spread from the centre of inertia: {metrics['max_angle_spread_rad']:.2f} rad "
        f"({'stays within' if metrics['synchronous'] else 'exceeds'} pi)",
    ]


def cmd_run(args) -> int:
    from plant.model import GridModel
    from testbed.local_run import run_scenario
    from testbed.run_metrics import run_metrics
    from testbed.rundir import default_run_dir, write_run_dir
    from testbed.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.file)
    except ScenarioError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    model = GridModel.ieee39()
    result = run_scenario(scenario, model)
    tr = result.trajectory
    metrics = run_metrics(tr.t, tr.delta, tr.omega, tr.p_u, scenario, model.case)
    out = Path(args.out) if args.out else default_run_dir(scenario.name)
    write_run_dir(out, scenario.to_dict(), tr.t, tr.delta, tr.omega, tr.p_u, tr.gens, metrics, result.events)
    console = Console()
    console.print(summary_table(scenario.name, metrics))
    for line in summary_lines(metrics):
        console.print(line)
    console.print(f"run directory: {out}")
    return EXIT_OK


def cmd_bench(args) -> int:
    from testbed.bench import bench_plant

    if args.what == "plant":
        r = bench_plant(repeats=args.repeats)
        print(f"plant: {r['simulated_s']:g} s of F2 under CPFL ({r['steps']} RK4 steps), median of {r['runs']} runs: "
              f"{r['wall_s_median']:.3f} s wall = {r['realtime_factor']:.0f}x real time ({r['us_per_step']:.1f} us/step)")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="testbed", description="fedgrid: federated-learning grid-control testbed")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("validate", help="check scenario files (exit 2 on problems)")
    v.add_argument("files", nargs="+")
    v.set_defaults(func=cmd_validate)
    r = sub.add_parser("run", help="run a scenario in one process and write its run directory")
    r.add_argument("file")
    r.add_argument("--out", help="run directory (default logs/<timestamp>_<name>/)")
    r.set_defaults(func=cmd_run)
    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("what", choices=["plant"])
    b.add_argument("--repeats", type=int, default=5)
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
