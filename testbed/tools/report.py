"""``testbed report RUN_DIR``: ``report.md`` and PNG figures of a finished run.

Figures (``FIGURE_PX`` pixels each, under ``RUN_DIR/figures/``):

| file | what |
| --- | --- |
| ``omega.png`` | speed deviation omega_i (rad/s) of every generator, whole run and the first seconds (the paper's Fig. 3 panels) |
| ``delta.png`` | rotor angle relative to the centre of inertia, delta_i - delta_COI (rad), likewise |
| ``p_u.png`` | ESS set-points P_u,i (pu) |
| ``sources.png`` | the control source of every generator over time (none, DPFL, CPFL, NN, missing) with the grid events, emulated link faults, process outages and attack windows (hatched red) of the run |
| ``fl_loss.png`` | mean local loss and participants per federated round (runs that trained) |

With more than ``FEW_GENERATORS`` generators (WECC's 29, NPCC's 46) a legend of every line
cannot be read, so each trajectory figure is drawn differently (a case of up to
``FEW_GENERATORS``, IEEE 39's 10 included, is drawn as above): left, the whole run with every
generator a thin grey line and the ``HIGHLIGHTED`` of largest change from their first sample
(max over t of |y_i(t) - y_i(0)|) coloured and named in the legend; right, a heat map of the
first seconds of the change from t = 0, y_i(t) - y_i(0), one row per generator in the
case's order (the highlighted ones' names in their colours, the reference machine marked
``ref``), on a colour scale symmetric around 0 clipped at the ``CLIP_PERCENTILE`` of its
|values| (a colour bar with arrows says so); the figure is ``MANY_ROW_PX`` taller per
generator. ``sources.png`` then labels its rows in a smaller font, puts its legend beside the
plot and shades a link fault on the rows of the link's generators only. The emulated links'
table of ``report.md`` follows the case's order (G2 before G10), the agents read as runs of
it (``G1..G24, G26..G46``).

The trajectory figures shade the windows of the run's execution attacks (``adversaries``)
red. ``report.md`` has the scenario, the metrics table, the communication summary, the
adversaries and what the defences made of them (``metrics.json``'s ``adversaries``) and the
figures. Trajectories are drawn from at most ``MAX_POINTS`` samples per line (every n-th
sample), which keeps a report of a 300 s run around a second.
"""

from __future__ import annotations

import fnmatch
import math
from pathlib import Path

import numpy as np

from fedgrid.plant import laws
from fedgrid.plant.modes import Source
from fedgrid.testbed.contracts.adversaries import TRAINING
from fedgrid.testbed.contracts.rundir import SCENARIO_FILE, RunDirError, read_rounds, read_run_dir
from fedgrid.testbed.contracts.scenario import ScenarioError, grid_model, load_scenario
from fedgrid.testbed.runs.run_metrics import generator_runs, slip_text

FIGURE_PX = (1200, 500)
DPI = 100
MAX_POINTS = 4000
ZOOM_S = 20.0  # the right-hand panels: the first seconds
REPORT_FILE = "report.md"
FEW_GENERATORS = 10  # up to this many, one line per generator with a legend entry each (IEEE 39's figures)
HIGHLIGHTED = 6  # with more: the lines coloured and named, the others grey
CLIP_PERCENTILE = 99.5  # the heat map's colour scale ends at this percentile of |change| over its samples
MANY_ROW_PX = 11  # with more: the figure's extra height per generator beyond FEW_GENERATORS (px)
MARKED = {"fault": "red", "clear": "green", "trip": "orange", "process_killed": "black", "process_paused": "purple",
          "process_restarted": "gray", "process_resumed": "gray", "peer_lost": "brown", "peer_back": "teal"}


def _figure(panels: int = 1, n_gen: int = 0, **kw):
    """A figure of ``panels`` side by side, ``FIGURE_PX``, taller by ``MANY_ROW_PX`` per generator
    beyond ``FEW_GENERATORS``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, panels, figsize=(FIGURE_PX[0] / DPI, figure_height_px(n_gen) / DPI), dpi=DPI,
                             squeeze=False, **kw)
    return plt, fig, axes[0]


def figure_height_px(n_gen: int) -> int:
    """The figures' height (px): ``FIGURE_PX``'s for up to ``FEW_GENERATORS`` generators."""
    return FIGURE_PX[1] + MANY_ROW_PX * max(0, n_gen - FEW_GENERATORS)


def _save(plt, fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _thin(t: np.ndarray) -> slice:
    return slice(None, None, max(1, math.ceil(len(t) / MAX_POINTS)))


def _trajectory_figure(path: Path, t, y, gens, ylabel: str, title: str, attacks=(), reference: str | None = None) -> None:
    """``attacks``: (t0, t1) windows of the run's execution attacks, shaded red. More than
    ``FEW_GENERATORS``: ``_many_trajectory_figure`` (``reference`` marked)."""
    if len(gens) > FEW_GENERATORS:
        _many_trajectory_figure(path, t, y, gens, ylabel, title, attacks, reference)
        return
    plt, fig, (full, zoom) = _figure(2)
    s = _thin(t)
    n_zoom = int(np.searchsorted(t, min(ZOOM_S, t[-1]), side="right"))
    for i, g in enumerate(gens):
        full.plot(t[s], y[s, i], lw=0.8, label=g)
        zoom.plot(t[:n_zoom], y[:n_zoom, i], lw=0.8, label=g)
    full.set(xlabel="t (s)", ylabel=ylabel, title=title)
    zoom.set(xlabel="t (s)", ylabel=ylabel, title=f"{title}, first {t[n_zoom - 1]:g} s")
    for ax in (full, zoom):
        for i, (t0, t1) in enumerate(attacks):
            ax.axvspan(t0, min(t1, t[-1]), color="red", alpha=0.12, label="attack" if i == 0 and ax is zoom else None)
    zoom.legend(ncol=2, fontsize=7, loc="best")
    for ax in (full, zoom):
        ax.grid(alpha=0.3)
    _save(plt, fig, path)


def most_changed(y: np.ndarray, k: int = HIGHLIGHTED) -> list[int]:
    """The indices of the ``k`` columns of ``y`` [samples, generators] of largest
    ``max_t |y_i(t) - y_i(0)|`` (a non-finite sample counts as the largest), largest first,
    the first in the case's order on a tie."""
    change = np.abs(y - y[:1])
    change = np.where(np.isfinite(change), change, np.inf).max(axis=0)
    return [int(i) for i in np.argsort(-change, kind="stable")[:k]]


def _many_trajectory_figure(path: Path, t, y, gens, ylabel: str, title: str, attacks, reference) -> None:
    """Many generators (see the module doc): the whole run as lines, the ``HIGHLIGHTED`` of
    largest change coloured; the first ``ZOOM_S`` as a heat map of the change from t = 0, one
    row per generator."""
    plt, fig, (full, heat) = _figure(2, len(gens), gridspec_kw={"width_ratios": [1.0, 1.2]})
    s = _thin(t)
    n_zoom = int(np.searchsorted(t, min(ZOOM_S, t[-1]), side="right"))
    top = most_changed(y)
    colors = {i: f"C{j}" for j, i in enumerate(top)}
    others = [i for i in range(len(gens)) if i not in colors]
    from matplotlib.collections import LineCollection

    ts = t[s]
    grey = [full.add_collection(LineCollection([np.column_stack([ts, y[s, i]]) for i in others], lw=0.5,
                                               color="0.72", zorder=1))] if others else []
    lines = [full.plot(ts, y[s, i], lw=1.1, color=colors[i], zorder=2)[0] for i in top]
    full.autoscale_view()
    full.set(xlabel="t (s)", ylabel=ylabel)
    full.set_title(f"{title}\n{len(gens)} generators, coloured: the {len(top)} of largest change", fontsize=10)
    labels = [f"{g} ref" if g == reference else g for g in gens]
    full.legend(lines + grey[:1], [labels[i] for i in top] + ([f"the other {len(others)}"] if grey else []), ncol=2,
                fontsize=7, loc="best")
    full.grid(alpha=0.3)
    change = y[:n_zoom] - y[:1]
    size = np.abs(change[np.isfinite(change)])
    lim = float(np.percentile(size, CLIP_PERCENTILE)) if size.size else 0.0
    lim = lim if lim > 0 else 1.0
    clipped = bool(size.size and size.max() > lim)
    image = heat.imshow(change[_thin(t[:n_zoom])].T, aspect="auto", interpolation="nearest", cmap="RdBu_r",
                        vmin=-lim, vmax=lim, extent=(t[0], t[n_zoom - 1], len(gens) - 0.5, -0.5))
    bar = fig.colorbar(image, ax=heat, pad=0.01, fraction=0.05, extend="both" if clipped else "neither")
    bar.set_label(f"change of {ylabel}" + (f", clipped at ±{lim:.3g}" if clipped else ""), fontsize=8)
    heat.set_yticks(range(len(gens)), labels, fontsize=6 if len(gens) <= 60 else 4)
    for i, label in enumerate(heat.get_yticklabels()):
        if i in colors:
            label.set_color(colors[i])
            label.set_fontweight("bold")
    heat.set_xlabel("t (s)")
    heat.set_title(f"{title}, first {t[n_zoom - 1]:g} s\nchange from t = 0, one row per generator", fontsize=10)
    for t0, t1 in attacks:
        full.axvspan(t0, min(t1, t[-1]), color="red", alpha=0.12)
        for edge in (t0, t1):
            if edge <= t[n_zoom - 1]:
                heat.axvline(edge, color="red", lw=1.0, ls="--")
    _save(plt, fig, path)


def attack_windows(scenario, t_end: float) -> list[tuple[float, float]]:
    """The simulated windows of the scenario's execution attacks (measurement, set-point)."""
    return [a.window or (0.0, t_end) for a in scenario.adversaries if a.stage != TRAINING]


def coi_angles(delta: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """delta_i - delta_COI (rad), the centre of inertia weighted by H."""
    return delta - (delta @ inertia / inertia.sum())[:, None]


def _sources_figure(path: Path, t, source, gens, events: list[dict], attacks=()) -> None:
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch, Rectangle

    many = len(gens) > FEW_GENERATORS
    plt, fig, (ax,) = _figure(1, len(gens))
    s = _thin(t)
    shown = sorted(set(range(len(Source))) | {int(c) for c in np.unique(source)})  # the built-ins', and any user law's
    colours = [laws.source_colour(c) for c in range(shown[-1] + 1)]  # the registry's (plant.laws), by code
    ax.imshow(source[s].T, aspect="auto", interpolation="nearest", cmap=ListedColormap(colours),
              vmin=-0.5, vmax=len(colours) - 0.5, extent=(t[0], t[-1], len(gens) - 0.5, -0.5))
    ax.set_yticks(range(len(gens)), list(gens), **({"fontsize": 6 if len(gens) <= 60 else 4} if many else {}))
    for ev in events:
        color = MARKED.get(ev.get("kind"))
        if color is not None and ev.get("t") is not None:
            ax.axvline(ev["t"], color=color, lw=1.0, ls="--")
    def shade(what: str, t0: float, t1: float) -> None:
        rows = link_rows(what, gens) if many else []
        if not rows:  # every row: a few generators (IEEE 39's figure), or a link between no generators
            ax.axvspan(t0, t1, color="yellow", alpha=0.25)
        for i in rows:  # many generators: only the rows of the link's generators
            ax.add_patch(Rectangle((t0, i - 0.5), t1 - t0, 1.0, facecolor=(1.0, 1.0, 0.0, 0.25), edgecolor="goldenrod",
                                   lw=1.0))

    opened: dict[str, float] = {}
    for ev in events:  # emulated link faults as shaded windows
        if ev.get("kind") == "link_fault":
            opened[ev["what"]] = ev["t"]
        elif ev.get("kind") == "link_restored" and ev["what"].removesuffix(" ends") in opened:
            what = ev["what"].removesuffix(" ends")
            shade(what, opened.pop(what), ev["t"])
    for what, t0 in opened.items():
        shade(what, t0, t[-1])
    for t0, t1 in attacks:
        ax.axvspan(t0, min(t1, t[-1]), facecolor="none", edgecolor="red", hatch="//", lw=0.0)
    handles = [Patch(color=laws.source_colour(c), label=laws.source_name(c)) for c in shown]
    handles += [Patch(facecolor=(1.0, 1.0, 0.0, 0.25), edgecolor="goldenrod", label="link fault (its rows)") if many
                else Patch(color="yellow", alpha=0.25, label="link fault")]
    if attacks:
        handles += [Patch(facecolor="none", edgecolor="red", hatch="//", label="attack")]
    if many:  # outside the plot: over the rows of many generators it would hide some
        ax.legend(handles=handles, ncol=1, fontsize=8, loc="upper left", bbox_to_anchor=(1.005, 1.0))
    else:
        ax.legend(handles=handles, ncol=6, fontsize=8, loc="upper right")
    ax.set(xlabel="t (s)", title="control source per generator; dashed: grid events (red fault, green clear, orange trip), "
           "outages (black kill, purple pause, gray back)")
    _save(plt, fig, path)


def link_rows(what: str, gens) -> list[int]:
    """The rows (generator indices) of the link a ``link_fault`` event names (``loss on
    G12<->center (p = 0.3)``; an end may be a shell wildcard, ``*<->center``); [] when it names
    none of ``gens``."""
    link = what.split(" on ", 1)[1].split(" ", 1)[0] if " on " in what else ""
    ends = [e for e in link.replace("<->", "->").split("->") if e]
    return [i for i, g in enumerate(gens) if any(fnmatch.fnmatchcase(g, e) for e in ends)]


def _fl_figure(path: Path, rows: list[dict], clients: int) -> None:
    plt, fig, (loss, part) = _figure(2)
    r = [row["round"] for row in rows]
    loss.semilogy(r, [row["mean_local_loss"] for row in rows], "o-")
    loss.set(xlabel="round", ylabel="mean local loss (scaled MSE)", title="FL loss per round")
    part.bar(r, [len(row["participants"]) for row in rows])
    part.axhline(clients, color="gray", ls="--")
    part.set(xlabel="round", ylabel="participants", title=f"participants per round (of {clients})")
    for ax in (loss, part):
        ax.grid(alpha=0.3)
    _save(plt, fig, path)


def link_order(link: str, gens) -> tuple:
    """How the emulated links' table is sorted: by the generator at an end of the link in the
    case's order (G2 before G10), then the link's text; links between no generators last."""
    ends = link.split("->")
    index = [gens.index(e) for e in ends if e in gens]
    return (min(index) if index else len(gens), link)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:.3g}"
    return str(v)


def _ess_lines(m: dict, gens: list[str], scenario) -> list[str]:
    """The ESS section: per generator the energy it moved, its peak and steady power, its
    final state of charge and its time to synchronism (``run_metrics.ess_metrics``); nothing
    for a ``metrics.json`` written before those figures existed."""
    if "time_to_synchronism_s" not in m:
        return []
    rated = "rated (the set-points saturate, `ess`)" if m.get("ess_rated") else "unlimited (no `ess` section)"
    lines = ["", "## ESS and synchronism", "",
             f"ESS {rated}. Energy over {generator_runs(scenario.agents, gens)}: {_fmt(m['ess_energy_pu_s'])} pu s = "
             f"{_fmt(m['ess_energy_mwh'])} MWh, peak {_fmt(m['ess_peak_pu'])} pu; time to synchronism "
             f"{_fmt(m['time_to_synchronism_s'])} s.", "",
             "| generator | energy (pu s) | energy (MWh) | peak (pu) | steady (pu) | SOC at end | time to synchronism (s) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for g in gens:
        row = m["generators"][g]
        lines.append(f"| {g} | {_fmt(row['ess_energy_pu_s'])} | {_fmt(row['ess_energy_mwh'])} | "
                     f"{_fmt(row['ess_peak_pu'])} | {_fmt(row['ess_steady_pu'])} | {_fmt(row['ess_soc_end'])} | "
                     f"{_fmt(row['sync_time_s'])} |")
    return lines


def _adversary_lines(adv: dict | None) -> list[str]:
    """The report's adversaries section (``metrics.json``'s ``adversaries``): the attacks, and
    what the defences made of them."""
    if not adv:
        return []
    lines = ["", "## Adversaries", ""] + [f"- {a}" for a in adv["attacks"]]
    det = adv.get("detection")
    if det is not None:
        lines += ["", f"Detection by the strategy's exclusions: {det['true_positives']} liars excluded, "
                  f"{det['false_negatives']} kept, {det['false_positives']} honest clients excluded "
                  f"(precision {_fmt(det['precision'])}, recall {_fmt(det['recall'])}); distance of the global model "
                  f"from the clean one: {_fmt(adv.get('model_distance'))} (relative L2)."]
        lines += ["", "| round | liars | excluded |", "| --- | --- | --- |"]
        lines += [f"| {r['round']} | {', '.join(r['liars']) or '-'} | {', '.join(r['excluded']) or '-'} |"
                  for r in det["rounds"]]
    if adv.get("attacked"):
        lines += ["", "| attacked generator | ESS energy (pu s) | peak set-point (pu) | pole slips |", "| --- | --- | --- | --- |"]
        lines += [f"| {g} | {_fmt(r['ess_energy_pu_s'])} | {_fmt(r['ess_peak_pu'])} | {r['pole_slips']} |"
                  for g, r in adv["attacked"].items()]
    return lines


def make_report(run_dir: Path) -> Path:
    """Write ``report.md`` and ``figures/*.png`` into ``run_dir``; returns the report's path."""

    run_dir = Path(run_dir)
    run = read_run_dir(run_dir)
    tr, m, sc = run.trajectory, run.metrics, run.scenario
    try:  # the resolved scenario again: its case (the inertia constants), the agents and the reference
        scenario = load_scenario(run_dir / SCENARIO_FILE)
    except ScenarioError as exc:
        raise RunDirError(f"{run_dir / SCENARIO_FILE}: unreadable ({exc.problems[0]})") from None
    gens = [str(g) for g in tr["gens"]]
    figs = run_dir / "figures"
    figs.mkdir(exist_ok=True)
    t = tr["t"]
    inertia = np.asarray(grid_model(scenario).case.inertia_s, dtype=float)
    spans = attack_windows(scenario, float(t[-1]))
    ref = scenario.reference
    _trajectory_figure(figs / "omega.png", t, tr["omega"], gens, "omega (rad/s)", "speed deviation", spans, ref)
    _trajectory_figure(figs / "delta.png", t, coi_angles(tr["delta"], inertia), gens, "delta - delta_COI (rad)",
                       "rotor angle from the centre of inertia", spans, ref)
    _trajectory_figure(figs / "p_u.png", t, tr["p_u"], gens, "P_u (pu)", "ESS set-point", spans, ref)
    _sources_figure(figs / "sources.png", t, tr["source"], gens, run.events, spans)
    if "p_ess" in tr:  # ESS ratings: what the ESS delivered, and its charge
        _trajectory_figure(figs / "p_ess.png", t, tr["p_ess"], gens, "P_ESS (pu)", "ESS power delivered (rated)",
                           reference=ref)
        _trajectory_figure(figs / "soc.png", t, tr["soc"], gens, "SOC", "ESS state of charge", reference=ref)
    rows = read_rounds(run_dir)
    if rows:
        clients = len((sc.get("federation") or {}).get("clients") or scenario.agents)
        _fl_figure(figs / "fl_loss.png", rows, clients)
    lines = [f"# {sc['name']}", "", sc.get("description") or "", "",
             f"Average stability time over {generator_runs(scenario.agents, gens)}: **{_fmt(m['average_stability_time_s'])} s**; "
             f"synchronous: **{'yes' if m['synchronous'] else 'no'}** "
             f"(pole slips against {scenario.reference}: {slip_text(m)}; "
             f"max angle spread from the centre of inertia {m['max_angle_spread_rad']:.2f} rad); "
             f"window {m['window_s']:g} s, control from {m['activation_time_s']:g} s.",
             "", "| generator | deployment | nadir (rad/s) | stability time (s) | DF (%) | hops | pole slips | steps by source |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    steps = m.get("control_steps", {})
    for g in gens:
        row = m["generators"][g]
        by_source = ", ".join(f"{s} {n}" for s, n in steps.get(g, {}).items())
        lines.append(f"| {g} | {sc['deployment'].get(g, '-')} | {_fmt(row['nadir'])} | {_fmt(row['stability_time_s'])} | "
                     f"{_fmt(row['df_percent'])} | {_fmt(row['hops'])} | {row.get('pole_slips', '-')} | {by_source} |")
    lines += _ess_lines(m, gens, scenario)
    comm = m.get("communication", {})
    if comm.get("links"):
        lines += ["", "## Emulated links", "", "| link | kind | sent | delivered | late | dropped | duplicated |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for link, kinds in sorted(comm["links"].items(), key=lambda item: link_order(item[0], gens)):
            for kind, c in sorted(kinds.items()):
                lines.append(f"| {link} | {kind} | {c['sent']} | {c['delivered']} | {c['late']} | {c['dropped']} | {c['duplicated']} |")
    if comm.get("outages"):
        lines += ["", "## Outages", ""] + [f"- t = {_fmt(e.get('t'))} s: {e['what']}" for e in comm["outages"]]
    if rows:
        partial = [r["round"] for r in rows if len(r["participants"]) < clients]
        lines += ["", "## Federated training", "",
                  f"{len(rows)} rounds, final mean local loss {rows[-1]['mean_local_loss']:.3e}; "
                  f"rounds without every client: {', '.join(map(str, partial)) or 'none'}."]
    lines += _adversary_lines(m.get("adversaries"))
    lines += ["", "## Figures", ""]
    for name in ("omega", "delta", "p_u", "p_ess", "soc", "sources", "fl_loss"):
        if (figs / f"{name}.png").exists():
            lines.append(f"![{name}](figures/{name}.png)")
    out = run_dir / REPORT_FILE
    out.write_text("\n".join(lines) + "\n")
    return out
