#!/usr/bin/env python
"""Benchmark of ``rcopt design --task painting`` (issue 6: under 60 s on this 2-core machine).

Runs the command end to end in a fresh interpreter: imports, the three reference designs
(IPOPT), 80 trials per method, the stability certificate, the C package and the report. The
first run is *cold*: an empty rollout cache (``$RCOPT_CACHE_DIR``, so gcc compiles the rollout)
and an empty matplotlib cache (``$MPLCONFIGDIR``, so the font list is rebuilt), as on a fresh
install; the later runs are *warm* (same caches). Prints one JSON line with the wall times,
the in-process stage timings of the last run (from its metrics.json) and the load average.

Usage::

    python benchmarks/design_painting.py --repeat 3 [--task painting] [--limit 60]

Exit code 1 when a run exceeds ``--limit`` seconds or does not exit 0.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path


def run_once(task: str, env: dict[str, str], extra: Sequence[str]) -> tuple[float, int, dict]:
    """Wall time, exit code and metrics.json of one ``rcopt design`` run in a new interpreter."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "report"
        cmd = [sys.executable, "-m", "rcopt", "design", "--task", task, "--out", str(out), *extra]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
        wall = time.perf_counter() - t0
        metrics = {}
        if (out / "metrics.json").exists():
            metrics = json.loads((out / "metrics.json").read_text())
        if proc.returncode != 0:
            sys.stderr.write(proc.stderr)
        return wall, proc.returncode, metrics


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="painting", help="task name or problem file")
    parser.add_argument("--repeat", type=int, default=3, help="warm runs after the cold one")
    parser.add_argument("--limit", type=float, default=60.0, help="time limit per run, s")
    parser.add_argument("extra", nargs="*", help="more arguments for rcopt design (after --)")
    args = parser.parse_args(argv)

    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as caches:
        env = dict(os.environ)
        env["RCOPT_CACHE_DIR"] = str(Path(caches) / "rcopt")
        env["MPLCONFIGDIR"] = str(Path(caches) / "matplotlib")
        cold, code, metrics = run_once(args.task, env, args.extra)
        codes = [code]
        warm = []
        for _ in range(args.repeat):
            wall, code, metrics = run_once(args.task, env, args.extra)
            warm.append(wall)
            codes.append(code)
    load_after = os.getloadavg()
    methods = metrics.get("methods", {})
    result = {
        "command": f"rcopt design --task {args.task} --out DIR " + " ".join(args.extra),
        "cold_s": round(cold, 2),
        "warm_s_min": round(min(warm), 2) if warm else None,
        "warm_s_median": round(statistics.median(warm), 2) if warm else None,
        "warm_s_max": round(max(warm), 2) if warm else None,
        "exit_codes": codes,
        "in_process_s": {k: round(v, 2) for k, v in metrics.get("timings_s", {}).items()},
        "ipopt_s": {m: (v["design"]["ipopt"] or {}).get("wall_s") for m, v in methods.items()},
        "final_rms_rad": {m: v["final_rms_rad"] for m, v in methods.items()},
        "rms_falling": {m: v["rms_falling"] for m, v in methods.items()},
        "certified": metrics.get("stability", {}).get("certified"),
        "codegen": (metrics.get("codegen") or {}).get("status"),
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in load_after],
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(json.dumps(result))
    slowest = max([cold, *warm])
    return 0 if slowest < args.limit and all(c == 0 for c in codes) else 1


if __name__ == "__main__":
    sys.exit(main())
