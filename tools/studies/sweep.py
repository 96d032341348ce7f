"""`swarm sweep FILE.toml`: any scenario key swept over a product of values, with seeds.

Writes into --out: trials.jsonl (the durable record, one line per finished
trial), trials.csv (the tidy table: one row per trial, every axis value,
the seed and every metric of tools/studies/trial_metrics.py), summary.csv
and summary.json (per cell), sweep.toml (the sweep that ran, --set applied)
and figures/. Interrupted, `--resume` runs only the trials not yet written.
The trials run in a local process pool, or with --scheduler on a Dask cluster.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarm.config import ConfigError
from swarm.tools.markdown import table as markdown_table
from swarm.tools.progress import Progress
from swarm.tools.studies import sweep_store
from swarm.tools.studies.sweep_plan import Plan, Trial, load_plan
from swarm.tools.studies.sweep_run import Rows, Task, run_local
from swarm.tools.studies.trial_metrics import METRICS

MAX_WORKERS = 1024


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", help="a sweep file, or a built-in one: lattice, random-layout, pocket, box")
    parser.add_argument("--schema", action="store_true", help="print the JSON Schema of a sweep file and exit")
    parser.add_argument("--out", help="the sweep's folder (default: ./sweep-NAME)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the sweep begun in --out: run only the trials not yet written")
    parser.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                        help="change the sweep file, e.g. sweep.seeds=2, set.world.duration=30, "
                             "axes.robots.count=[1,10] (a TOML value); repeatable")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local processes (default: every core; 1: in this process)")
    parser.add_argument("--batch", type=int, help="trials per task (sweep.batch)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run the tasks on a Dask cluster: tcp://HOST:8786 or tls://HOST:8786 "
                             "(the [cluster] extra; docs/experiments.md, \"A cluster\")")
    parser.add_argument("--scheduler-timeout", type=float, default=30.0, metavar="S",
                        help="how long to wait for the scheduler (s)")
    parser.add_argument("--tls-ca", help="tls://: the CA certificate of the cluster")
    parser.add_argument("--tls-cert", help="tls://: this client's certificate")
    parser.add_argument("--tls-key", help="tls://: this client's key")
    parser.add_argument("--check", action="store_true", help="read and check the sweep, say its size, run nothing")
    parser.add_argument("--no-figures", action="store_true", help="write the tables only")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")


def _tasks(trials: Sequence[Trial], batch: int) -> list[Task]:
    return [[(t.key, t.scenario) for t in trials[i:i + batch]] for i in range(0, len(trials), batch)]


def run(args: argparse.Namespace) -> int:
    if args.schema:
        from swarm.tools.studies.sweep_keys import json_schema
        print(json.dumps(json_schema(), indent=1))
        return 0
    if args.file is None:
        raise ConfigError("give a sweep file (or a built-in one: lattice, random-layout, pocket, box)")
    if not 1 <= args.workers <= MAX_WORKERS:
        raise ConfigError(f"--workers: must be 1 … {MAX_WORKERS}, got {args.workers}")
    sets = list(args.set) + ([f"sweep.batch={args.batch}"] if args.batch is not None else [])
    plan = load_plan(args.file, sets)
    cluster = None
    if args.scheduler or args.tls_ca or args.tls_cert or args.tls_key:
        if not args.scheduler:
            raise ConfigError("--tls-ca, --tls-cert, --tls-key: need --scheduler tls://HOST:PORT")
        from swarm.tools.studies.cluster import Cluster
        cluster = Cluster(args.scheduler, args.tls_ca, args.tls_cert, args.tls_key, args.scheduler_timeout)
        cluster.check()
    if args.check:
        print(f"{plan.source}: {plan.name}: {len(plan.trials)} trials ({len(plan.trials) // len(plan.seeds)} "
              f"cells × {len(plan.seeds)} seeds), {len(_tasks(plan.trials, plan.batch))} tasks of up to "
              f"{plan.batch}; axes: {', '.join(plan.columns) or '(none)'}")
        return 0
    with contextlib.ExitStack() as stack:
        client = None
        if cluster is not None:   # before the log: an unreachable cluster leaves nothing behind
            from swarm.tools.studies.cluster import connect
            client = stack.enter_context(connect(cluster))
        return _sweep(args, plan, client)


def _sweep(args: argparse.Namespace, plan: Plan, client: Any) -> int:
    out = Path(args.out or f"sweep-{plan.name}")
    log = sweep_store.TrialLog(out, plan, args.resume)
    pending = [t for t in plan.trials if t.key not in log.rows]
    # the trials done before are its initial count, not work of this run's rate
    progress = Progress(len(plan.trials), "trial", f"sweep {plan.name}", initial=len(plan.trials) - len(pending))
    if log.rows or log.dropped:
        progress.write(f"sweep {plan.name}: resuming: {len(log.rows)} of {len(plan.trials)} trials done"
                       + (f"; {log.dropped} unreadable lines of {log.path} skipped" if log.dropped else ""))
    started, ran = time.monotonic(), 0

    def done(rows: Rows) -> None:
        nonlocal ran
        ran += log.append(rows)
        progress.set(len(log.rows))
        minutes = (time.monotonic() - started) / 60.0
        if minutes > 0:
            progress.postfix(f"{ran / minutes:.0f} trials/min")

    try:
        if pending:
            tasks = _tasks(pending, plan.batch)
            progress.begin()
            if client is not None:
                from swarm.tools.studies.cluster import run_cluster
                progress.write(f"sweep {plan.name}: {len(tasks)} tasks to {args.scheduler}, "
                               f"{len(client.nthreads())} workers now")
                run_cluster(client, plan.fingerprint, tasks, done)
            else:
                run_local(tasks, args.workers, done)
    except KeyboardInterrupt:
        progress.close()
        print(f"swarm sweep: interrupted: {len(log.rows)} of {len(plan.trials)} trials are in {log.path}; "
              "the same command with --resume runs the rest", file=sys.stderr)
        return 130
    progress.close()
    report = finish(plan, log.rows, out, figures=not args.no_figures)
    if args.json:
        print(json.dumps(report))
    else:
        _print(plan, report, out)
    return 0


def finish(plan: Plan, finished: dict[str, dict[str, Any]], out: Path, figures: bool = True) -> dict[str, Any]:
    """The tables (and figures) of the trials finished so far; the report."""
    rows = sweep_store.table(plan, finished)
    out.mkdir(parents=True, exist_ok=True)
    columns = ("trial", *plan.columns, "seed", *METRICS)
    sweep_store.write_csv(out / "trials.csv", rows, columns)
    cells = sweep_store.summary(plan, rows)
    if cells:
        sweep_store.write_csv(out / "summary.csv", cells, tuple(cells[0]))
    drawn = []
    if figures and rows:
        from swarm.tools.studies.sweep_figures import default_figures, draw
        drawn = [str(draw(plan, rows, f, out / "figures")) for f in (plan.figures or default_figures(plan))]
    report = {"sweep": plan.name, "source": plan.source, "description": plan.description,
              "fingerprint": plan.fingerprint, "columns": list(plan.columns), "seeds": list(plan.seeds),
              "trials": len(rows), "summary": cells, "figures": drawn}
    sweep_store.write_json(out / "summary.json", report)
    return report


def _print(plan: Plan, report: dict[str, Any], out: Path) -> None:
    def number(value: float | None, form: str) -> str:
        return "-" if value is None else format(value, form)

    print(f"{plan.name}: {report['trials']} trials in {out}/trials.csv")
    cells = [(*("-" if c[k] is None else c[k] for k in plan.columns), c["trials"],
              number(c["pass_rate_mean"], ".3f"), number(c["min_distance_min"], ".3f"),
              number(c["collisions_max"], ".0f"), number(c["velocity_error_max"], ".2e"),
              number(c["position_error_max"], ".2f")) for c in report["summary"]]
    print(markdown_table((*plan.columns, "trials", "pass rate", "min distance, worst (m)", "collisions, most",
                          "max vel. error (m/s)", "max pos. error (m)"), cells,
                         "l" * len(plan.columns) + "rrrrrr"))
