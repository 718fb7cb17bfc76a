"""The ``testbed`` command line."""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from fedgrid.plant.network import SHIPPED_CASES, CaseError, load_case
from fedgrid.plant.powerflow import PowerFlowError
from fedgrid.testbed.contracts.access import SECRETS_FILE, AccessError, load_credential, load_secrets
from fedgrid.testbed.contracts.names import AGGREGATOR, PHASES, PLANT, Phase
from fedgrid.testbed.contracts.rundir import RunDirError, default_run_dir
from fedgrid.testbed.contracts.scenario import Scenario, ScenarioError, grid_model, load_scenario
from fedgrid.testbed.runs.host import add_host_arguments, run_host
from fedgrid.testbed.runs.orchestrator import up
from fedgrid.testbed.runs.pipeline import run_to_dir
from fedgrid.testbed.runs.run_metrics import generator_runs, slip_text
from fedgrid.testbed.shells.bus import add_tls_arguments, tls_from
from fedgrid.testbed.shells.node import main as node_main
from fedgrid.testbed.shells.phase_roles import role_names
from fedgrid.testbed.shells.workers import train_workers
from fedgrid.testbed.tools import (
    bench_fl,
    bench_flood,
    bench_plant,
    bench_scale,
    bench_sweep,
    bench_train,
    bench_transport,
    cache_tool,
    case_tool,
)
from fedgrid.testbed.tools.chaos import ChaosError, run_chaos
from fedgrid.testbed.tools.experiment import ExperimentError, is_experiment_file, load_experiment, run_experiment
from fedgrid.testbed.tools.experiment.summary import SUMMARY_JSON, SUMMARY_MD
from fedgrid.testbed.tools.monitor import find_run, run_monitor
from fedgrid.testbed.tools.progress import Progress
from fedgrid.testbed.tools.report import make_report
from fedgrid.testbed.tools.router_config import DEFAULT_LISTEN, secrets_for, write_router_config
from fedgrid.testbed.tools.topology import parse_areas, reference_of, tables_text, topology_tables

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


def _fmt(x, digits=2) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def cmd_validate(args) -> int:
    status = EXIT_OK
    for path in args.files:
        try:
            if is_experiment_file(Path(path)):
                n = len(load_experiment(Path(path)).cells)
                print(f"{path}: ok (experiment, {n} scenarios)")
            else:
                load_scenario(path)
                print(f"{path}: ok")
        except (ScenarioError, ExperimentError) as exc:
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


def summary_lines(metrics: dict, scenario: Scenario) -> list[str]:
    return [
        f"average stability time {generator_runs(scenario.agents, scenario.generators)}: "
        f"{_fmt(metrics['average_stability_time_s'], 1)} s "
        f"(stabilized: {'yes' if metrics['stabilized'] else 'no'})",
        f"pole slips against {scenario.reference}: {slip_text(metrics)}; max angle spread from the centre of inertia: "
        f"{metrics['max_angle_spread_rad']:.2f} rad",
    ]


def print_summary(scenario: Scenario, metrics: dict, out) -> None:
    console = Console()
    console.print(summary_table(scenario.name, metrics))
    for line in summary_lines(metrics, scenario):
        console.print(line)
    console.print(f"run directory: {out}")


def _load_or_report(path: str):
    """The scenario, or None after printing its problems (the caller exits 2)."""

    try:
        return load_scenario(path)
    except ScenarioError as exc:
        if is_experiment_file(Path(path)):
            print(f"{path}: an experiment file (a set of scenarios): run it with testbed experiment {path}",
                  file=sys.stderr)
        else:
            print(str(exc), file=sys.stderr)
        return None


def cmd_run(args) -> int:
    scenario = _load_or_report(args.file)
    if scenario is None:
        return EXIT_USAGE
    if scenario.outages:
        print(f"{args.file}: its outages kill and pause real processes, which testbed run (one process) "
              "does not have: use testbed up", file=sys.stderr)
        return EXIT_USAGE
    try:
        train_workers(1)  # FEDGRID_TRAIN_WORKERS, if set, must be a number
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    out = Path(args.out) if args.out else default_run_dir(scenario.name)
    metrics = run_to_dir(scenario, out, grid_model(scenario), retrain=args.retrain, say=print)
    print_summary(scenario, metrics, out)
    _report(out)
    return EXIT_OK


def _report(out: Path) -> None:
    """The run's report and figures; a failure to draw them is said, not fatal (the run stands)."""

    try:
        print(f"report: {make_report(out)}")
    except Exception as exc:  # matplotlib or a damaged run directory: the run itself is complete
        print(f"no report for {out}: {type(exc).__name__}: {exc}", file=sys.stderr)


def cmd_report(args) -> int:
    try:
        print(f"report: {make_report(Path(args.run_dir))}")
    except RunDirError as exc:
        print(exc, file=sys.stderr)
        return EXIT_USAGE
    return EXIT_OK


def cmd_monitor(args) -> int:
    endpoint, run_id, credential = args.connect, args.run, None
    try:
        if args.credentials:
            credential = load_credential(Path(args.credentials))
            run_id = run_id or credential.run_id
        if credential is None or endpoint is None:
            try:
                found = find_run(Path(args.logs), run_id)
                endpoint, run_id = endpoint or found.endpoint, found.run_id
                credential = credential or found.credential
            except LookupError:
                if endpoint is None or run_id is None:
                    raise
                # no run directory here: sign in anonymously (an --insecure run; a secure router refuses it)
        tls = tls_from(args)
    except (LookupError, AccessError, ValueError) as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    try:
        return run_monitor(endpoint, run_id, credential=credential, tls=tls)
    except Exception as exc:  # zenoh's own errors: a router that is not there, a refused credential
        print(f"cannot monitor run {run_id} at {endpoint}: {str(exc).split(' at ')[0]}", file=sys.stderr)
        return EXIT_FAIL


def cmd_experiment(args) -> int:
    if args.jobs < 1:
        print(f"--jobs: expected a count >= 1, found {args.jobs}", file=sys.stderr)
        return EXIT_USAGE
    if args.ray is not None and args.jobs > 1:
        print("--jobs with --ray: the Ray cluster decides how many run at once (one CPU per run); give one of them",
              file=sys.stderr)
        return EXIT_USAGE
    try:
        summary = run_experiment(Path(args.target), Path(args.out) if args.out else None, say=print, jobs=args.jobs,
                                 ray=args.ray)
    except ExperimentError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    print(summary.markdown)
    print(f"summary: {summary.out / SUMMARY_MD} and {SUMMARY_JSON}")
    return EXIT_OK if summary.ok else 1


def cmd_up(args) -> int:
    scenario = _load_or_report(args.file)
    if scenario is None:
        return EXIT_USAGE
    remote = tuple(r for r in (args.remote or "").split(",") if r)
    unknown = [r for r in remote if r not in role_names(scenario) or r == PLANT]
    if unknown:
        print(f"--remote: unknown or non-remote roles {unknown} (agents, center, aggregator)", file=sys.stderr)
        return EXIT_USAGE
    if AGGREGATOR in remote and scenario.training is not None:
        print("--remote: the aggregator of a training runs on this host (its checkpoints and the model are the run "
              "directory's); its clients may be remote", file=sys.stderr)
        return EXIT_USAGE
    if remote and not args.connect:
        print("--remote needs --connect (a router the other hosts reach; the embedded one listens on loopback)",
              file=sys.stderr)
        return EXIT_USAGE
    try:
        tls = tls_from(args)
        secrets = load_secrets(Path(args.secrets)) if args.secrets else None
    except (AccessError, ValueError) as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    if remote and secrets is not None and not secrets.hosts:
        print(f"--remote: {args.secrets} has no launcher for another host (write the run's policy with "
              "testbed router-config SCENARIO --out DIR --hosts NAME)", file=sys.stderr)
        return EXIT_USAGE
    if args.insecure:
        print("warning: --insecure: the bus has no authentication and no access control; any process that reaches "
              "the router can act as any role", file=sys.stderr)
    try:
        result = up(scenario, Path(args.out) if args.out else None, args.connect, args.clock, remote,
                    progress=Progress(scenario, sys.stdout), retrain=args.retrain, insecure=args.insecure,
                    secrets=secrets, tls=tls)
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    if result.code != 0:
        print(f"testbed up failed: {result.reason}", file=sys.stderr)
        return result.code
    print_summary(scenario, result.metrics, result.out)
    if result.steps_per_s:
        print(f"{result.steps_per_s:.0f} steps/s; start-up {result.startup_s:.1f} s")
    _report(result.out)
    return EXIT_OK


def cmd_chaos(args) -> int:
    scenario = _load_or_report(args.file)
    if scenario is None:
        return EXIT_USAGE
    try:
        return run_chaos(args.file, scenario, args.trials, args.seed, args.signals, args.roles, args.per_trial,
                         Path(args.out) if args.out else None, args.trial, args.keep, say=print,
                         only_phases=args.phases)
    except ChaosError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE


def cmd_node(args) -> int:
    argv = [args.role, "--run-id", args.run_id, "--connect", args.connect, "--scenario", args.scenario]
    for flag in ("out", "clock", "credentials", "tls_ca", "tls_cert", "tls_key"):
        if getattr(args, flag):
            argv += [f"--{flag.replace('_', '-')}", getattr(args, flag)]
    argv += ["--phase", args.phase] + (["--resume"] if args.resume else [])
    return node_main(argv)


def cmd_router_config(args) -> int:
    try:
        secrets = secrets_for(Path(args.target), linked=args.linked,
                              hosts=tuple(h for h in (args.hosts or "").split(",") if h))
        if args.tls_ca_key and not args.tls_ca:
            raise ValueError("--tls-ca-key issues certificates of the CA --tls-ca: give both")
        tls = tls_from(args) if args.tls_cert or args.tls_key or not args.tls_ca_key else None
        issue = (Path(args.tls_ca), Path(args.tls_ca_key)) if args.tls_ca_key else None
        path = write_router_config(secrets, Path(args.out), args.listen, tls, connect_to=args.connect_to,
                                   issue_from=issue, insecure_link=args.insecure_link)
    except (AccessError, ScenarioError, ValueError, OSError) as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    up_at = "the hub's endpoint" if args.connect_to else args.listen
    if args.insecure_link and secrets.linked:
        print("warning: linked routers over plain TCP (--insecure-link): the second router cannot authenticate the "
              "hub (it trusts a Zenoh id anyone may claim) and the link is not encrypted", file=sys.stderr)
    print(f"run {secrets.run_id}: {path} (start the router with it: zenohd -c {path}),\n"
          f"  {path.parent / SECRETS_FILE} for testbed up --connect {up_at} --secrets ...,\n"
          f"  {path.parent / 'credentials'}/ for the other hosts"
          + "".join(f"\n    (on {h[len('host/'):]}: testbed host {h[len('host/'):]} --roles ROLES --connect {args.listen} "
                    f"--out DIR --credentials {path.parent / 'credentials'})" for h in secrets.hosts)
          + (f"\n  {path.parent / 'tls'}/ a certificate and key per process (--tls-ca {args.tls_ca} --tls-cert "
             f"{path.parent / 'tls'} --tls-key {path.parent / 'tls'}; copy the keys over a secure channel)"
             if args.tls_ca_key else ""))
    return EXIT_OK


def cmd_bench(args) -> int:
    # SIGTERM as Ctrl-C: a bench stops the routers and processes it started (its finally blocks)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    if args.what == "transport":
        r = bench_transport.bench_transport(steps=args.steps or 3000, repeats=args.repeats or 5)
        print(bench_transport.results_text(r))
    if args.what == "fl":
        r = bench_fl.bench_fl(Path(args.scenario) if args.scenario else bench_fl.DEFAULT_SCENARIO)
        print(bench_fl.results_text(r))
    if args.what == "train":  # the bench of the training phase
        if (args.workers is not None and args.workers < 1) or (args.repeats is not None and args.repeats < 1):
            print("--workers and --repeats: expected counts >= 1", file=sys.stderr)
            return EXIT_USAGE
        try:
            r = bench_train.bench_train(Path(args.scenario) if args.scenario else bench_fl.DEFAULT_SCENARIO,
                                        args.workers, args.repeats or 1)
        except (ScenarioError, ValueError) as exc:
            print(f"bench train: {exc}", file=sys.stderr)
            return EXIT_USAGE
        print(bench_train.results_text(r))
        if not r["same_model"]:
            return 1
    if args.what == "sweep":
        if args.seeds is not None and args.seeds < 1:
            print(f"--seeds: expected a count >= 1, found {args.seeds}", file=sys.stderr)
            return EXIT_USAGE
        try:
            r = bench_sweep.bench_sweep(Path(args.experiment) if args.experiment else bench_sweep.DEFAULT_EXPERIMENT,
                                        args.seeds)
        except bench_sweep.SweepFailed as exc:
            print(f"bench sweep: {exc}", file=sys.stderr)
            return 1
        print(bench_sweep.results_text(r))
    if args.what == "plant":
        r = bench_plant.bench_plant(repeats=args.repeats or 5)
        print(bench_plant.results_text(r))
    if args.what == "scale":
        cases = tuple(args.cases.split(",")) if args.cases else bench_scale.CASES
        unknown = [c for c in cases if c not in SHIPPED_CASES]
        if unknown or (args.steps is not None and args.steps < 100):
            print(f"--cases: shipped cases ({', '.join(SHIPPED_CASES)}), found {args.cases!r}" if unknown else
                  f"--steps: expected 100 or more (the fault is on at 0.5 s, cleared at 0.75 s), found {args.steps}",
                  file=sys.stderr)
            return EXIT_USAGE
        print(bench_scale.results_text(bench_scale.bench_scale(args.steps or 300, cases)))
    if args.what == "flood":
        if args.hogs < 0 or (args.repeats is not None and args.repeats < 1):
            print("--hogs, --repeats: expected counts (>= 0, >= 1)", file=sys.stderr)
            return EXIT_USAGE
        print(bench_flood.results_text(bench_flood.bench_flood(repeats=args.repeats or 3, hogs=args.hogs)))
    return EXIT_OK


def cmd_topology(args) -> int:
    try:
        case = load_case(args.case)
        t = topology_tables(case, reference_of(case, args.reference), parse_areas(args.areas, case.n_gen))
    except (CaseError, PowerFlowError, ValueError) as exc:
        print(f"topology: {args.case}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(tables_text(t))
    return EXIT_OK


def cmd_case(args) -> int:
    if args.what == "list":
        print(case_tool.shipped_text())
        return EXIT_OK
    try:
        r = case_tool.import_folder([Path(f) for f in args.files], Path(args.out), args.faults)
    except (CaseError, PowerFlowError, OSError) as exc:
        print(f"case import: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    print(case_tool.import_text(r))
    return EXIT_OK


def cmd_cache(args) -> int:
    root = Path(args.cache)
    print(cache_tool.list_text(root) if args.what == "list" else cache_tool.prune_text(root, args.all))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="testbed", description="fedgrid: federated-learning grid-control testbed")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("validate", help="check scenario and experiment files (exit 2 on problems)")
    v.add_argument("files", nargs="+")
    v.set_defaults(func=cmd_validate)
    r = sub.add_parser("run", help="run a scenario in one process and write its run directory")
    r.add_argument("file")
    r.add_argument("--out", help="run directory (default logs/<timestamp>_<name>/)")
    r.add_argument("--retrain", action="store_true", help="train even if the model cache has this model")
    r.set_defaults(func=cmd_run)
    u = sub.add_parser("up", help="run the scenario as separate processes over Zenoh")
    u.add_argument("file")
    u.add_argument("--out", help="run directory (default logs/<timestamp>_<name>/)")
    u.add_argument("--connect", help="use this Zenoh router (e.g. tcp/10.0.0.5:7447) instead of starting one")
    u.add_argument("--clock", choices=["lockstep", "realtime"], help="overrides the scenario's runtime.clock")
    u.add_argument("--remote", help="comma-separated roles run on other hosts, started there by `testbed host` "
                                    "(needs --connect)")
    u.add_argument("--retrain", action="store_true", help="train even if the model cache has this model")
    u.add_argument("--secrets", help="with --connect: the external router's secrets.json (testbed router-config)")
    u.add_argument("--insecure", action="store_true", help="no authentication or access control on the bus "
                                                             "(debugging only; prints a warning)")
    add_tls_arguments(u)
    u.set_defaults(func=cmd_up)
    n = sub.add_parser("node", help="run one role (e.g. an agent on another host) against a router")
    n.add_argument("role", help="center | aggregator | agent/<Gi> (a generator with an agent: agent/G2 ... agent/G10 "
                                "on IEEE 39) | plant")
    n.add_argument("--run-id", required=True)
    n.add_argument("--connect", required=True)
    n.add_argument("--scenario", required=True)
    n.add_argument("--out")
    n.add_argument("--clock", choices=["lockstep", "realtime"])
    n.add_argument("--phase", choices=list(PHASES), default=Phase.EXECUTE)
    n.add_argument("--resume", action="store_true", help="aggregator: continue from the checkpoint in --out")
    n.add_argument("--credentials", help="this role's credential file (0600), from testbed router-config")
    add_tls_arguments(n)
    n.set_defaults(func=cmd_node)
    h = sub.add_parser("host", help="on another host: start that host's roles of a run (every phase) as the "
                                    "run's orchestrator asks")
    add_host_arguments(h)
    h.set_defaults(func=run_host)
    rc = sub.add_parser("router-config", help="write a zenohd configuration (users, access control, rate caps, TLS) "
                                              "and the credential files of a run, for an external router and other hosts")
    rc.add_argument("target", help="a scenario file (a new run id and credentials) or a running run's directory")
    rc.add_argument("--out", required=True, help="directory for zenohd.json5, users.txt, secrets.json, credentials/")
    rc.add_argument("--listen", default=DEFAULT_LISTEN, help=f"the router's endpoint (default {DEFAULT_LISTEN}; "
                                                             "tls/HOST:PORT with --tls-*)")
    rc.add_argument("--linked", action="store_true", help="a new run whose router (the hub) a second router may link "
                                                          "to (a router user in the secrets; over tls/ the hub's "
                                                          "certificate names hub/RUN_ID, the second's router)")
    rc.add_argument("--hosts", help="comma-separated names of other hosts, each with a launcher (testbed host NAME): "
                                    "a credential for each")
    rc.add_argument("--connect-to", metavar="ENDPOINT", help="the second of two linked routers: link to the hub at "
                                                             "ENDPOINT (target: the hub's --out directory; a tls/ "
                                                             "ENDPOINT: the hub known by its certificate)")
    add_tls_arguments(rc)
    rc.add_argument("--tls-ca-key", metavar="KEY", help="the CA's private key (PEM, unencrypted): issue the router's "
                                                        "certificate (unless --tls-cert) and one per process into "
                                                        "OUT/tls/, each naming its user (the router binds them)")
    rc.add_argument("--insecure-link", action="store_true", help="allow linked routers over plain TCP: the second "
                                                                 "router then knows the hub by a Zenoh id that "
                                                                 "nothing authenticates, the link is not encrypted "
                                                                 "(one machine or a trusted network only)")
    rc.set_defaults(func=cmd_router_config)
    mo = sub.add_parser("monitor", help="a live read-only view of a running testbed (q or Ctrl-C to leave)")
    mo.add_argument("--connect", help="the run's Zenoh router (default: from the run's processes.json)")
    mo.add_argument("--run", help="the run id (default: the newest running testbed under --logs)")
    mo.add_argument("--logs", default="logs", help="where run directories are (default logs/)")
    mo.add_argument("--credentials", help="a monitor credential file (default: the run's, from its directory)")
    add_tls_arguments(mo)
    mo.set_defaults(func=cmd_monitor)
    rp = sub.add_parser("report", help="write report.md and figures/*.png for a finished run directory")
    rp.add_argument("run_dir")
    rp.set_defaults(func=cmd_report)
    e = sub.add_parser("experiment", help="run an experiment file, a scenario, or a directory of scenarios, and tabulate")
    e.add_argument("target", help="an experiment file (grid of variants and tables), a scenario file, or a directory of them")
    e.add_argument("--out", help="directory for the runs and the summary (default logs/experiments/<timestamp>_<name>/)")
    e.add_argument("--jobs", type=int, default=1, help="runs at once on this machine (default 1)")
    e.add_argument("--ray", metavar="ADDRESS", help="run every run as a task on the Ray cluster at ADDRESS (host:port, "
                   "or auto); --out must be shared storage, or the runs are shipped back (pip install -e \".[ray]\")")
    e.set_defaults(func=cmd_experiment)
    c = sub.add_parser("chaos", help="run a scenario N times under testbed up, signal a random process in each, "
                                     "check invariants")
    c.add_argument("file")
    c.add_argument("--trials", type=int, help="number of trials (after the baseline, trial 0)")
    c.add_argument("--seed", type=int, default=0, help="seed of the plan (default 0)")
    c.add_argument("--signals", help="comma-separated subset of kill,stop,term,freeze,deadlock,spin (default "
                                     "kill,stop,term); freeze: the cgroup freezer (docker pause), deadlock / spin: the "
                                     "process's main thread blocks / busy-loops (SIGUSR1 / SIGUSR2)")
    c.add_argument("--roles", help="comma-separated shell patterns of the victims, e.g. router,plant,agent/* "
                                   "(default all)")
    c.add_argument("--phases", help="comma-separated phases to strike in (default every phase of the scenario)")
    c.add_argument("--per-trial", type=int, default=1, help="signals per trial (default 1)")
    c.add_argument("--out", help="output directory (default logs/chaos/<timestamp>_<name>/)")
    c.add_argument("--trial", type=int, help="run the baseline and only this trial (a replay)")
    c.add_argument("--keep", action="store_true", help="keep the run directories of passing trials")
    c.set_defaults(func=cmd_chaos)
    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("what", choices=["plant", "transport", "fl", "train", "sweep", "scale", "flood"])
    b.add_argument("--scenario", help="fl, train: the scenario (default scenarios/f2_full_decentral.yaml)")
    b.add_argument("--repeats", type=int, help="rounds of each arm (default 5; train: 1)")
    b.add_argument("--workers", type=int, help="train: training processes of the parallel arm (default: the CPUs)")
    b.add_argument("--steps", type=int, help="transport: lockstep steps per run (default 3000); scale: per case "
                                             "(default 300, at least 100)")
    b.add_argument("--cases", help="scale: comma-separated shipped cases (default kundur,ieee14,ieee39,wecc,npcc)")
    b.add_argument("--experiment", help="sweep: the experiment file (default scenarios/experiments/table3.yaml)")
    b.add_argument("--seeds", type=int, help="sweep: run it with this many seeds instead of its own")
    b.add_argument("--hogs", type=int, default=0, help="flood: busy processes beside it (a loaded machine)")
    b.set_defaults(func=cmd_bench)
    t = sub.add_parser("topology", help="the weights and slow-coherency areas a case's topology gives, beside "
                                        "IIWFedAvg's (Tables I and IV)")
    t.add_argument("case", nargs="?", default="ieee39", help="a shipped case (ieee39, the default) or a case folder")
    t.add_argument("--reference", help="the machine without an agent, not a client (default: the one of largest H, "
                                       "IEEE 39's G1)")
    t.add_argument("--areas", default="2,3,4", help="comma-separated numbers of slow-coherency areas (default 2,3,4)")
    t.set_defaults(func=cmd_topology)
    ca = sub.add_parser("case", help="import a case (PSS/E .raw + .dyr, MATPOWER .m + .dyr) as a case folder, or list "
                                     "the shipped ones")
    cs = ca.add_subparsers(dest="what", required=True)
    ci = cs.add_parser("import", help="convert FILE... into the case folder --out (with a README naming sources and "
                                      "units, and a fault library if it has none)")
    ci.add_argument("files", nargs="+", help="one .raw (PSS/E v32/v33) or .m (MATPOWER) and its .dyr file(s)")
    ci.add_argument("--out", required=True, help="the case folder to write (grid.case names it)")
    ci.add_argument("--faults", type=int, default=5, help="contingencies of the fault library written when the folder "
                                                         "has no faults.csv (default 5; 0: none)")
    cs.add_parser("list", help="the shipped cases: buses, machines, faults, reference")
    ca.set_defaults(func=cmd_case)
    mc = sub.add_parser("cache", help="list the model cache's entries, or prune those no run can find again")
    mc.add_argument("what", choices=["list", "prune"], help="list: every entry, newest first; prune: remove the entries "
                                                           "trained by other code and the incomplete ones")
    mc.add_argument("--cache", default=str(cache_tool.DEFAULT_CACHE),
                    help=f"the cache folder (default {cache_tool.DEFAULT_CACHE}, testbed run's and up's; an "
                         "experiment's is OUT/cache/models)")
    mc.add_argument("--all", action="store_true", help="prune: remove every entry")
    mc.set_defaults(func=cmd_cache)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # a scenario's module:Class (a user's strategy) imports from the current directory, as
    # under `python -m`, which is how `testbed up` starts its processes
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader left (``testbed topology | head``): nothing more to say
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the interpreter's final flush stays silent
        return 141


if __name__ == "__main__":
    sys.exit(main())
