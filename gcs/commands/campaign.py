"""``sweepsearch campaign``: seeds x algorithms x scenarios on the fast simulator, like the seed's
Fig. 10/11, with the full-knowledge bound.

    sweepsearch campaign [--scenario C.toml ..] [--seeds 50 | --seeds 1-50]
        [--algorithms sweep-search,random,attractive] [--time-limit T] [--start launch|strips]
        [--workers 2 | --dask tcp://host:8786] --out DIR [common flags]

Writes into DIR (all or nothing): ``campaign.csv`` and ``campaign.md`` (per scenario and
algorithm: served users at 1x, 1.25x, 1.5x the sweep lower bound A/(n 2R_d v) and their ratio to
the full-knowledge bound, the time to reach 99 % of it, the ratio at the end of the sweep, the
crossover after which sweep and search stays ahead of each baseline), ``curves.csv`` (mean and
10-90 % band per algorithm every 10 s, and the bound), ``runs.csv`` (one line per run),
``served-vs-time.png`` (the figure) and ``report.html`` (the table and the figure in one page).
"""

from __future__ import annotations

import argparse
import csv
import io
import logging
import re
import resource
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from gcs.config_io import add_common_flags, load_area, parse_float, scenario_from_args
from gcs.output_dir import check_target, staged_output
from mission.errors import InvalidConfig, InvalidInput
from sitl_mock.campaign import (
    ALL_ALGORITHMS,
    BAND,
    BASELINES,
    LOWER_BOUND_MULTIPLES,
    PAPER_ALGORITHMS,
    REACH_FRACTION,
    STARTS,
    SWEEP_FAMILY,
    CampaignResult,
    CampaignScenario,
    FieldRecord,
    check_algorithms,
    run_campaign,
)

if TYPE_CHECKING:  # rich: imported where a table or a progress bar is drawn
    from rich.table import Table

log = logging.getLogger(__name__)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "campaign",
        help="many seeds x algorithms x scenarios: table and served-users-vs-time figure",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--scenario", action="append", metavar="C.toml",
                   help="a scenario config (repeat for several; default: --config, else the "
                        "seed's Table 2)")
    p.add_argument("--seeds", default="50", metavar="N|A-B|A,B,..",
                   help="seeds: a count N (1..N), a range A-B or a list (default: 50)")
    p.add_argument("--algorithms", default=",".join(PAPER_ALGORITHMS),
                   metavar=",".join(PAPER_ALGORITHMS),
                   help=f"comma-separated, from {', '.join(ALL_ALGORITHMS)} "
                        "(default: the seed's three)")
    p.add_argument("--time-limit", dest="time_limit", metavar="T",
                   help="simulated seconds per run (default: each scenario's time_limit_s)")
    p.add_argument("--start", choices=STARTS, default="launch",
                   help="launch: the fleet starts at the launch point, as `simulate` does; "
                        "strips: each drone starts at its own sweep's first waypoint, as the "
                        "sweep lower bound assumes (default: launch)")
    p.add_argument("--workers", default="2", metavar="N",
                   help="local worker processes (default: 2; 1 runs in this process)")
    p.add_argument("--dask", metavar="tcp://HOST:PORT",
                   help="run on this Dask distributed scheduler instead of local processes")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (created if missing; existing files of other names stay)")
    add_common_flags(p)
    p.set_defaults(run=run)


def parse_seeds(text: str) -> list[int]:
    """``50`` -> 1..50; ``3-7`` -> 3..7; ``1,5,9`` -> those."""
    t = text.strip()
    try:
        if re.fullmatch(r"\d+", t):
            n = int(t)
            if n < 1:
                raise ValueError
            return list(range(1, n + 1))
        m = re.fullmatch(r"(-?\d+)\s*-\s*(-?\d+)", t)
        if m:
            a, b = int(m.group(1)), int(m.group(2))
            if b < a:
                raise ValueError
            return list(range(a, b + 1))
        seeds = [int(s) for s in t.split(",")]
    except ValueError:
        raise InvalidInput("--seeds", f"cannot read {text!r}",
                           "give a count (50), a range (1-50) or a list (1,2,3)") from None
    if len(set(seeds)) != len(seeds):
        raise InvalidInput("--seeds", f"{text!r} names a seed twice", "name each seed once")
    return seeds


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise InvalidInput("--workers", f"{text!r} is not a whole number",
                           "give a process count >= 1") from None
    if n < 1:
        raise InvalidInput("--workers", f"must be at least 1, got {n}", "give >= 1")
    return n


def _scenarios(args: argparse.Namespace) -> list[CampaignScenario]:
    paths = args.scenario or [args.config]
    out = []
    for path in paths:
        try:
            config = scenario_from_args(argparse.Namespace(**{**vars(args), "config": path}))
        except InvalidConfig as exc:
            if args.scenario and exc.field.startswith("--config"):
                raise InvalidConfig("--scenario" + exc.field[len("--config"):], exc.problem,
                                    exc.fix) from exc
            raise
        area = load_area(args, config)
        name = config.name if path is None else Path(path).stem
        out.append(CampaignScenario(name=name, config=config, area=area, start=args.start))
    return out


def _fmt(v: float | None, digits: int = 0) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


TABLE_COLUMNS = (
    "scenario", "algorithm", "runs", "bound_mean",
    *[f"{k}_{m:g}x" for m in LOWER_BOUND_MULTIPLES for k in ("served", "ratio")],
    *[f"in_place_{m:g}x" for m in LOWER_BOUND_MULTIPLES],
    "t99_mean_s", "t99_reached", "end_ratio", "sweep_end_ratio", "sweep_done_mean_s",
    "sweeps_unfinished", "crossover_random_s", "crossover_attractive_s", "max_speed_m_s",
    "min_separation_m",
)


def table_rows(result: CampaignResult) -> list[dict[str, str]]:
    rows = []
    for sc in result.scenarios:
        s = result.summary(sc.name)
        for a, x in s.algorithms.items():
            row = {"scenario": sc.name, "algorithm": a, "runs": str(x.runs),
                   "bound_mean": _fmt(s.oracle_mean, 1)}
            for m in LOWER_BOUND_MULTIPLES:
                row[f"served_{m:g}x"] = _fmt(x.served_at[m], 1)
                row[f"ratio_{m:g}x"] = _fmt(x.ratio_at[m], 4)
                row[f"in_place_{m:g}x"] = _fmt(x.in_place_at[m], 1)
            row.update({
                "t99_mean_s": _fmt(x.time_to_reach_s, 1), "t99_reached": str(x.reached),
                "end_ratio": _fmt(x.end_ratio, 4), "sweep_end_ratio": _fmt(x.sweep_end_ratio, 4),
                "sweep_done_mean_s": _fmt(x.sweep_done_s, 1),
                "sweeps_unfinished": str(x.sweeps_unfinished) if a in SWEEP_FAMILY else "-",
                "max_speed_m_s": _fmt(x.max_speed_m_s, 3),
                "min_separation_m": _fmt(x.min_separation_m, 1),
            })
            for b in BASELINES:
                row[f"crossover_{b}_s"] = _fmt(x.crossover_s.get(b), 0)
            rows.append(row)
    return rows


def table_csv(result: CampaignResult) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=TABLE_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(table_rows(result))
    return buf.getvalue()


def report_html(result: CampaignResult, figure: Path, *, command: str) -> str:
    """``report.html``: the table as a table and the figure inlined, one page to open or send."""
    import base64
    import html

    from gcs.report import PAGE_CSS

    png = base64.b64encode(figure.read_bytes()).decode("ascii")
    head = "".join(f'<th scope="col">{html.escape(c)}</th>' for c in TABLE_COLUMNS)
    rows = ["<tr>" + "".join(f"<td>{html.escape(row[c])}</td>" for c in TABLE_COLUMNS)
            + "</tr>" for row in table_rows(result)]
    body = ["<h1>sweep-search campaign</h1>",
            f"<p>{html.escape(command)}</p>",
            "<h2>Users served over time</h2>",
            f'<p><img class="plot" src="data:image/png;base64,{png}" '
            'alt="users served over time per algorithm, with the full-knowledge bound"></p>',
            "<h2>Per scenario and algorithm</h2>",
            '<div style="overflow-x:auto"><table class="spots">',
            f"<thead><tr>{head}</tr></thead>", "<tbody>", *rows, "</tbody>", "</table></div>",
            '<p>The same in <a href="campaign.md">campaign.md</a> and '
            '<a href="campaign.csv">campaign.csv</a>.</p>']
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>sweep-search campaign</title>\n<style>{PAGE_CSS}</style>\n</head>\n"
            "<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


def curves_csv(result: CampaignResult) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scenario", "algorithm", "t", "mean", f"p{BAND[0]:g}", f"p{BAND[1]:g}",
                "in_place_mean", "bound_mean"])
    for sc in result.scenarios:
        s = result.summary(sc.name)
        for a in result.algorithms:
            lo, hi = s.band[a]
            for g, t in enumerate(s.times_s):
                w.writerow([sc.name, a, f"{t:g}", f"{s.mean[a][g]:.1f}", f"{lo[g]:.1f}",
                            f"{hi[g]:.1f}", f"{s.in_place_mean[a][g]:.1f}",
                            f"{s.oracle_mean:.1f}"])
    return buf.getvalue()


def runs_csv(result: CampaignResult) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scenario", "seed", "algorithm", "users", "bound", "served_end", "sweep_done_s",
                "clusters_found", "simulated_s", "wall_s", "max_speed_m_s", "min_separation_m"])
    for f in result.fields:
        for r in f.runs:
            w.writerow([f.scenario, f.seed, r.algorithm, f.users, f.oracle_served,
                        int(r.served[-1]), _fmt(r.sweep_done_s, 1), r.clusters_found,
                        f"{r.simulated_s:g}", f"{r.wall_s:.3f}", f"{r.max_speed_m_s:.3f}",
                        f"{r.min_separation_m:.1f}"])
    return buf.getvalue()


def table_markdown(result: CampaignResult, *, command: str = "") -> str:
    lines = ["# Campaign: served users vs time (seed Fig. 10/11)", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [f"Served = users within R_d of the deployment found so far; bound = full-knowledge "
              f"placement of n disks knowing every user (`best_placement`); T_lb = sweep lower "
              f"bound A/(n 2R_d v). Ratios are means over seeds of served/bound. "
              f"t99 = mean time to reach {REACH_FRACTION:.0%} of the bound (runs reaching it). "
              f"In place = users within R_d of the drones where they are.", ""]
    for sc in result.scenarios:
        s = result.summary(sc.name)
        lines += [f"## {sc.name} ({s.seeds} seeds, start: {sc.start}, T_lb = {s.lower_bound_s:.0f}"
                  f" s, bound {s.oracle_mean:.0f} users on average)", ""]
        heads = ["algorithm", *[f"served at {m:g} T_lb (ratio)" for m in LOWER_BOUND_MULTIPLES],
                 "t99 s (reached)", "ratio at sweep end", "sweep done s",
                 *[f"in place {m:g} T_lb" for m in LOWER_BOUND_MULTIPLES],
                 "crossover vs random s", "crossover vs attractive s"]
        lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
        for a, x in s.algorithms.items():
            cells = [a, *[f"{x.served_at[m]:.0f} ({x.ratio_at[m]:.4f})"
                          for m in LOWER_BOUND_MULTIPLES],
                     f"{_fmt(x.time_to_reach_s)} ({x.reached}/{x.runs})",
                     _fmt(x.sweep_end_ratio, 4), _fmt(x.sweep_done_s),
                     *[f"{x.in_place_at[m]:.0f}" for m in LOWER_BOUND_MULTIPLES],
                     *[_fmt(x.crossover_s.get(b)) if a in SWEEP_FAMILY else "" for b in BASELINES]]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        paper = s.algorithms.get("sweep-search")
        if paper is not None and paper.crossover_s:
            known = [v for v in paper.crossover_s.values() if v is not None]
            if len(known) == len(paper.crossover_s):
                lines += [f"Sweep and search is ahead of every baseline (mean curves) at every "
                          f"time from {max(known):.0f} s on.", ""]
            else:
                lines += ["Sweep and search is not ahead of every baseline at the time limit.", ""]
    lines += [f"Wall time {result.wall_s:.1f} s; simulator speed "
              f"{result.simulated_seconds_per_wall_second():.0f} simulated s per wall s per run.",
              ""]
    return "\n".join(lines)


def figure_png(result: CampaignResult, path: Path) -> None:
    """Per scenario (columns): on top, users served by the deployment found vs time, mean and
    10-90 % band per algorithm, with the full-knowledge bound (the seed's Fig. 10/11); below,
    the mean users served by the drones where they are."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(result.scenarios)
    fig, axes = plt.subplots(2, k, figsize=(6.5 * k, 8.0), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 2]}, sharex="col")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for col, sc in enumerate(result.scenarios):
        ax, ax2 = axes[0][col], axes[1][col]
        s = result.summary(sc.name)
        for i, a in enumerate(result.algorithms):
            c = colours[i % len(colours)]
            lo, hi = s.band[a]
            ax.fill_between(s.times_s, lo, hi, color=c, alpha=0.18, linewidth=0)
            ax.plot(s.times_s, s.mean[a], color=c, label=a)
            ax2.plot(s.times_s, s.in_place_mean[a], color=c, label=a)
        for a_ in (ax, ax2):
            a_.axhline(s.oracle_mean, color="k", linestyle="--", linewidth=1,
                       label="full-knowledge bound")
            for m in LOWER_BOUND_MULTIPLES:
                a_.axvline(m * s.lower_bound_s, color="grey", linestyle=":", linewidth=0.8)
            a_.set_ylim(0, s.oracle_mean * 1.08)
            a_.grid(alpha=0.3)
        paper = s.algorithms.get("sweep-search")
        if paper is not None and paper.crossover_s and None not in paper.crossover_s.values():
            t = max(v for v in paper.crossover_s.values() if v is not None)
            ax.axvline(t, color="tab:red", linestyle="-.", linewidth=0.8,
                       label=f"crossover {t:.0f} s")
        ax.set_title(f"{sc.name}: {s.seeds} seeds, start {sc.start}, band "
                     f"{BAND[0]:g}-{BAND[1]:g} %")
        ax.set_ylabel("served by the deployment found")
        ax.legend(loc="lower right", fontsize=8)
        ax2.set_ylabel("served by the drones in place")
        ax2.set_xlabel("search time (s); dotted: 1, 1.25, 1.5 x sweep lower bound")
        ax2.set_xlim(0, s.times_s[-1])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _console_table(result: CampaignResult) -> Table:
    from rich.table import Table

    table = Table(title="campaign: served / full-knowledge bound")
    for col in ("scenario", "algorithm", *[f"{m:g} T_lb" for m in LOWER_BOUND_MULTIPLES],
                "t99 s", "sweep end", "crossover s"):
        table.add_column(col, justify="right")
    for sc in result.scenarios:
        s = result.summary(sc.name)
        for a, x in s.algorithms.items():
            cross = [v for v in x.crossover_s.values()]
            table.add_row(sc.name, a, *[f"{x.ratio_at[m]:.3f}" for m in LOWER_BOUND_MULTIPLES],
                          _fmt(x.time_to_reach_s), _fmt(x.sweep_end_ratio, 4),
                          "-" if not cross or None in cross else f"{max(cross):.0f}")
    return table


def _command_line() -> str:
    return "sweepsearch " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def peak_memory_mb() -> tuple[float, float]:
    """Peak resident memory (MB) of this process and of its largest finished child."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return own, children


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    out = check_target(Path(args.out))
    seeds = parse_seeds(args.seeds)
    algorithms = check_algorithms([a.strip() for a in args.algorithms.split(",") if a.strip()])
    workers = _workers(args.workers)
    limit = None if args.time_limit is None else parse_float(args.time_limit, "--time-limit",
                                                             unit="seconds")
    scenarios = _scenarios(args)
    if limit is not None:
        scenarios = [replace(s, config=replace(s.config, time_limit_s=limit)) for s in scenarios]
    console = Console(stderr=True)
    total = len(scenarios) * len(seeds)
    start = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console, transient=False) as progress:
        bar = progress.add_task(f"{len(algorithms)} algorithms x {total} fields", total=total)

        def on_field(rec: FieldRecord) -> None:
            progress.update(bar, advance=1, description=f"{rec.scenario} seed {rec.seed}")

        result = run_campaign(scenarios, seeds=seeds, algorithms=algorithms, time_limit_s=limit,
                              workers=workers, dask_address=args.dask, on_field=on_field)
    wall = time.perf_counter() - start
    with staged_output(out) as staging:
        (staging / "campaign.csv").write_text(table_csv(result), encoding="utf-8")
        (staging / "campaign.md").write_text(
            table_markdown(result, command=_command_line()), encoding="utf-8")
        (staging / "curves.csv").write_text(curves_csv(result), encoding="utf-8")
        (staging / "runs.csv").write_text(runs_csv(result), encoding="utf-8")
        figure_png(result, staging / "served-vs-time.png")
        (staging / "report.html").write_text(
            report_html(result, staging / "served-vs-time.png", command=_command_line()),
            encoding="utf-8")
    own, children = peak_memory_mb()
    Console(width=max(Console().width, 120)).print(_console_table(result))
    Console().print(f"{total * len(algorithms)} runs in {wall:.1f} s wall -> {out}; peak memory "
                    f"{own:.0f} MB here, {children:.0f} MB in the largest worker")
    return 0
