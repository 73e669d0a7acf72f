#!/usr/bin/env python
"""Benchmark of the lifted ILC convergence check at long horizons (issue 14, item 3).

Times :func:`rcopt.ilc_convergence.ilc_convergence` for the painting gains (Kp = kp = 100,
Kd = kd = 20, two joints with the same gains, so one is computed and reused), h = 1 ms,
N = 40 000 samples (a 40 s trial at 1 kHz), Delta = 1 ms and 5 ms, without and with a
20 Hz Q-filter. Each implementation runs in its own interpreter (``PYTHONPATH`` set to its
tree), imports and a small warm-up call (which loads ``scipy.signal`` for the Q-filter) are
not timed; wall and CPU time (``time.process_time``) of every call are recorded, with the
numbers (norm, rho, the proven upper bound of the norm, verdict) so that two implementations
can be compared.

With ``--old DIR`` (another rcopt tree, e.g. ``git worktree add --detach /tmp/rcopt_old
main``) the old and the new code alternate, ``--repeat`` times each, in one run, so
that their ratio is measured under the same load.

Usage::

    python benchmarks/ilc_convergence_long.py [--n 40000] [--repeat 3] [--old /tmp/rcopt_old]

Prints one JSON line per run and per implementation, then a summary table (medians).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

CASES = ((1, None), (1, 20.0), (5, None), (5, 20.0))  # (delta in samples, Q cutoff in Hz)
HERE = Path(__file__).resolve().parents[1]


def worker(n: int) -> dict:
    """Time every case once in this interpreter (imports and a warm-up call excluded)."""
    import resource

    from rcopt.ilc_convergence import ilc_convergence

    kw = dict(sample_time_s=1e-3)
    ilc_convergence(100, 20, 100, 20, duration_s=0.1, Delta_s=1e-3, q_filter_cutoff_hz=20.0, **kw)
    rows = []
    for delta, fc in CASES:
        w0, c0 = time.perf_counter(), time.process_time()
        r = ilc_convergence(
            [100, 100],
            [20, 20],
            [100, 100],
            [20, 20],
            duration_s=n * 1e-3,
            Delta_s=delta * 1e-3,
            q_filter_cutoff_hz=fc,
            **kw,
        )
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        j = r.joints[0]
        rows.append({
            "delta": delta,
            "q_filter_hz": fc,
            "wall_s": wall,
            "cpu_s": cpu,
            "norm": j.norm,
            "norm_method": j.norm_method,
            "rho": j.rho,
            "rho_method": j.rho_method,
            "norm_upper_bound": j.norm_upper_bound,
            "norm_bound_method": j.norm_bound_method,
            "verdict": r.verdict,
        })
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"N": n, "cases": rows, "peak_rss_mb": peak_mb}


def run(tree: Path, n: int) -> dict:
    """One worker run of the rcopt tree at ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--n", str(n)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _rel(a: float | None, b: float | None) -> float | None:
    if a is None or b is None:
        return None
    return abs(a - b) / abs(b)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=40000, help="horizon N in samples")
    parser.add_argument("--repeat", type=int, default=3, help="runs per implementation")
    parser.add_argument("--old", type=Path, help="another rcopt tree to run side by side")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.n)))
        return 0
    trees = {"new": HERE}
    if args.old is not None:
        trees["old"] = args.old.resolve()
    results: dict[str, list[dict]] = {k: [] for k in trees}
    load = [os.getloadavg()[0]]
    for rep in range(args.repeat):
        for name, tree in trees.items():
            res = run(tree, args.n)
            results[name].append(res)
            load.append(os.getloadavg()[0])
            print(json.dumps({"run": rep + 1, "impl": name, **res}), flush=True)
    summary = []
    for i, (delta, fc) in enumerate(CASES):
        row: dict = {"delta": delta, "q_filter_hz": fc}
        for name in trees:
            cases = [r["cases"][i] for r in results[name]]
            row[f"{name}_wall_s"] = round(statistics.median(c["wall_s"] for c in cases), 3)
            row[f"{name}_cpu_s"] = round(statistics.median(c["cpu_s"] for c in cases), 3)
            row[f"{name}_norm"] = cases[0]["norm"]
            row[f"{name}_rho"] = cases[0]["rho"]
            row[f"{name}_rho_method"] = cases[0]["rho_method"]
            row[f"{name}_upper"] = cases[0].get("norm_upper_bound")
            row[f"{name}_verdict"] = cases[0]["verdict"]
        if "old" in trees:
            pairs = [
                o["cases"][i]["wall_s"] / nw["cases"][i]["wall_s"]
                for o, nw in zip(results["old"], results["new"], strict=True)
            ]
            row["old_over_new_wall_pairs"] = [round(p, 1) for p in pairs]
            row["old_over_new_cpu"] = round(row["old_cpu_s"] / row["new_cpu_s"], 1)
            row["norm_rel_diff"] = _rel(row["new_norm"], row["old_norm"])
            row["rho_rel_diff"] = _rel(row["new_rho"], row["old_rho"])
            row["upper_rel_diff"] = _rel(row["new_upper"], row["old_upper"])
        summary.append(row)
    print(json.dumps({
        "summary": summary,
        "peak_rss_mb": {k: max(r["peak_rss_mb"] for r in v) for k, v in results.items()},
        "load_1min": [round(x, 2) for x in (min(load), max(load))],
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
