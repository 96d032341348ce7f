"""`swarm bench study`: trials per minute of the lattice study, one trial per pool task
(`swarm experiment --batch 1`) against batches of T trials stepped together
(world/batch.py), and the peak memory of each, in one run.

Every case runs in a fresh interpreter (``python -m swarm.tools.studies.study_bench
CASE``), so its peak resident memory is its own: the study's main process and the
largest of its pool's workers, as the kernel counted them (getrusage). Each case
gets enough trials that every worker has a full batch.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

from swarm.tools import markdown
from swarm.tools.progress import BEAT_S, Progress
from swarm.tools.studies.experiment import Trial, run_trials

SIZES = (1, 8, 64, 256)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), metavar="T",
                   help=f"batch sizes to time (default {' '.join(map(str, SIZES))})")
    p.add_argument("--robots", type=int, default=20, metavar="N", help="robots per trial (default 20)")
    p.add_argument("--delta", type=float, default=1.4, help="the lattice's gap, m (default 1.4)")
    p.add_argument("--duration", type=float, default=300.0, metavar="S",
                   help="simulated seconds per trial (default 300, the paper's)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="pool size (default: every core)")
    p.add_argument("--min-trials", type=int, default=16, metavar="K",
                   help="trials of a case at least (default 16; a case of T has workers x T)")


def case_trials(args: argparse.Namespace, batch: int) -> int:
    return max(args.min_trials, args.workers * batch)


def run_case(case: dict) -> dict:
    """One case in this process: the study's wall time and peak memory."""
    trials = [Trial("lattice", case["delta"], case["robots"], seed, "sakai", case["duration"], "diamond")
              for seed in range(case["trials"])]
    start = time.perf_counter()
    run_trials(trials, case["workers"], case["batch"], batched=case["batched"])
    seconds = time.perf_counter() - start
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime
    # ru_maxrss is in kB on Linux
    return {"seconds": seconds, "cpu_s": cpu, "rss_mb": own.ru_maxrss / 1024,
            "worker_rss_mb": (children if case["workers"] > 1 else own).ru_maxrss / 1024}


def bench_study(args: argparse.Namespace) -> list[dict]:
    rows: list[dict] = []
    cases = [("--batch 1", 1), *(("batched", t) for t in args.sizes)]
    bar = Progress(len(cases), "case", "bench study", beat=BEAT_S)
    for label, batch in cases:
        trials = case_trials(args, batch)
        bar.step(f"{trials} trials of {args.robots} robots, {label}" + (f" of {batch}" if label == "batched" else ""))
        case = {"delta": args.delta, "robots": args.robots, "duration": args.duration, "trials": trials,
                "workers": args.workers, "batch": batch, "batched": label == "batched"}
        out = subprocess.run([sys.executable, "-m", "swarm.tools.studies.study_bench", json.dumps(case)],
                             capture_output=True, text=True, check=True)
        measured = json.loads(out.stdout.splitlines()[-1])
        rate = 60.0 * trials / measured["seconds"]
        # per CPU-minute too: on a machine others share, the wall clock counts their work as well
        cpu_rate = 60.0 * trials / measured["cpu_s"]
        first = rows[0] if rows else {"trials_per_min": rate, "trials_per_cpu_min": cpu_rate}
        rows.append({"case": label, "batch": batch, "trials": trials, "seconds": round(measured["seconds"], 2),
                     "trials_per_min": round(rate, 1), "speedup": round(rate / first["trials_per_min"], 1),
                     "trials_per_cpu_min": round(cpu_rate, 1),
                     "cpu_speedup": round(cpu_rate / first["trials_per_cpu_min"], 1),
                     "rss_mb": round(measured["rss_mb"], 1), "worker_rss_mb": round(measured["worker_rss_mb"], 1)})
        bar.update()
    bar.close()
    return rows


def run(args: argparse.Namespace) -> int:
    """Trials/min of the lattice study, --batch 1 against batches of T, and each one's peak memory."""
    rows = bench_study(args)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"lattice study, n = {args.robots}, {args.duration:g} s, delta {args.delta}, {args.workers} workers")
    print(markdown.table(("case", "T", "trials", "wall (s)", "trials/min", "vs --batch 1", "trials/CPU-min",
                          "vs --batch 1", "main RSS", "worker RSS"),
                         ((r["case"], r["batch"], r["trials"], r["seconds"], r["trials_per_min"], f"{r['speedup']}x",
                           r["trials_per_cpu_min"], f"{r['cpu_speedup']}x", f"{r['rss_mb']} MB",
                           f"{r['worker_rss_mb']} MB") for r in rows), "lrrrrrrrrr"))
    return 0


if __name__ == "__main__":
    print(json.dumps(run_case(json.loads(sys.argv[1]))))
