#!/usr/bin/env python
"""Benchmark of ``rcopt --help`` and each subcommand's ``--help`` (issue 14 item 5: under 0.3 s).

Each run is a fresh interpreter (``python -m rcopt ... --help``, so the tree on ``PYTHONPATH``
is the one timed), its wall time from ``time.perf_counter`` around the child and its CPU time
(user + sys of the child) from ``resource.getrusage(RUSAGE_CHILDREN)``. ``--repeat`` runs per
command, interleaved across the commands; one JSON line with min / median / max per command and
the load average before and after.

Usage::

    python benchmarks/cli_help.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

COMMANDS = ((), ("design",), ("verify",), ("simulate",), ("sweep",), ("codegen",), ("check",))


def _run(args: tuple[str, ...]) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "rcopt", *args, "--help"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"rcopt {' '.join(args)} --help exited {done.returncode}: "
                         f"{done.stderr.strip()}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per command")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error(f"--repeat = {args.repeat}; expected a whole number >= 1")
    load0 = os.getloadavg()
    times: dict[str, list[tuple[float, float]]] = {" ".join(c) or "(none)": [] for c in COMMANDS}
    for _ in range(args.repeat):
        for c in COMMANDS:
            times[" ".join(c) or "(none)"].append(_run(c))
    load1 = os.getloadavg()
    out = {}
    for name, runs in times.items():
        wall = [w for w, _ in runs]
        cpu = [c for _, c in runs]
        out[name] = {"wall_s": {"min": round(min(wall), 3),
                                "median": round(statistics.median(wall), 3),
                                "max": round(max(wall), 3)},
                     "cpu_s_median": round(statistics.median(cpu), 3)}
    print(json.dumps({"command": "python -m rcopt [subcommand] --help", "runs": args.repeat,
                      "subcommand": out, "load_average_1_5_15": [load0, load1],
                      "python": platform.python_version(), "machine": platform.machine(),
                      "cpus": os.cpu_count()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
