#!/usr/bin/env python
"""Benchmark of ``rcopt design --task painting`` (issue 14: warm under 8 s, cold under 20 s).

Runs the command end to end in a fresh interpreter: imports, the three reference designs
(IPOPT), 80 trials per method, the stability certificate, the C package and the report. The
first run of a tree is *cold*: an empty rollout cache (``$RCOPT_CACHE_DIR``, so gcc compiles
the rollout) and an empty matplotlib cache (``$MPLCONFIGDIR``, so the font list is rebuilt),
as on a fresh install; the later runs are *warm* (same caches). Prints one JSON line with the
wall and CPU times (user + sys of the child and its children), the in-process stage timings
of the last run (from its metrics.json), the stage lines of the last run, and the load
average.

With ``--old DIR`` (another rcopt tree, e.g. ``git archive main rcopt | tar -x -C
/tmp/rcopt_old``) the old and the new tree alternate run by run, each with caches of its own,
so that their ratio is measured under the same load; the reports' numbers are compared (the
RMS error of every trial of every method, the certificate's numbers) and the largest relative
difference is printed.

Each child runs in an empty directory: ``python -m`` puts the working directory first on
``sys.path``, ahead of ``PYTHONPATH``, which selects the tree.

``--no-sdp-cache`` runs every child with ``RCOPT_SDP_CACHE=0``: the certificate solves every
SDP in every run (as after an edit that changes the LMIs), while the compiled code stays cached
after the cold run.

Usage::

    python benchmarks/design_painting.py --repeat 3 [--old /tmp/rcopt_old] [--no-sdp-cache]
        [--limit 60]

Exit code 1 when a run of the new tree exceeds ``--limit`` seconds or does not exit 0.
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
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_once(task: str, tree: Path, env: dict[str, str],
             extra: Sequence[str]) -> tuple[float, float, int, dict, dict, str]:
    """Wall time, CPU time, exit code, metrics.json, certificate.json and stderr of one run."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "report"
        cmd = [sys.executable, "-m", "rcopt", "design", "--task", task, "--out", str(out), *extra]
        c0, t0 = _child_cpu(), time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False,
                              env=dict(env, PYTHONPATH=str(tree)), cwd=tmp)
        wall, cpu = time.perf_counter() - t0, _child_cpu() - c0
        metrics, cert = {}, {}
        if (out / "metrics.json").exists():
            metrics = json.loads((out / "metrics.json").read_text())
        if (out / "stability" / "certificate.json").exists():
            cert = json.loads((out / "stability" / "certificate.json").read_text())
        if proc.returncode not in (0, 1):
            sys.stderr.write(proc.stderr)
        return wall, cpu, proc.returncode, metrics, cert, proc.stderr


#: Keys whose values are not results: wall times, the SDP solution cache's counts (a warm run
#: finds the cold run's answers) and the number of bounds the robustness bisection computed.
SKIP = ("time", "elapsed", "wall", "timing", "cached", "evaluations")

#: Keys skipped by their whole name: the decay LMI's bisection steps and solve counts (which
#: steps were solved, not their result: alpha = 0 is solved only when the first step fails).
SKIP_KEYS = ("bisection", "n_solves")


def _numbers(x: object, skip: tuple[str, ...] = SKIP) -> list:
    """Every number of a JSON document, wall times (and the other :data:`SKIP` and
    :data:`SKIP_KEYS` keys) aside, in document order."""
    if isinstance(x, dict):
        return [v for k, val in x.items()
                if not any(s in k for s in skip) and k not in SKIP_KEYS
                for v in _numbers(val, skip)]
    if isinstance(x, list):
        return [v for val in x for v in _numbers(val, skip)]
    if isinstance(x, bool) or x is None:
        return [x]
    if isinstance(x, int | float):
        return [float(x)]
    return [x]


def max_rel_diff(a: object, b: object) -> float | str:
    """Largest relative difference of two documents' numbers; a string when they differ
    otherwise (another structure, another word)."""
    na, nb = _numbers(a), _numbers(b)
    if len(na) != len(nb):
        return f"different structure ({len(na)} against {len(nb)} values)"
    worst = 0.0
    for x, y in zip(na, nb, strict=True):
        if isinstance(x, float) and isinstance(y, float):
            if x != y and not (x != x and y != y):
                worst = max(worst, abs(x - y) / max(abs(x), abs(y)))
        elif x != y:
            return f"{x!r} against {y!r}"
    return worst


def _stats(xs: list[float]) -> dict[str, float] | None:
    if not xs:
        return None
    return {"min": round(min(xs), 2), "median": round(statistics.median(xs), 2),
            "max": round(max(xs), 2)}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="painting", help="task name or problem file")
    parser.add_argument("--repeat", type=int, default=3, help="warm runs after the cold one")
    parser.add_argument("--limit", type=float, default=60.0, help="time limit per run, s")
    parser.add_argument("--old", type=Path, help="another rcopt tree to run side by side")
    parser.add_argument("--no-sdp-cache", action="store_true",
                        help="RCOPT_SDP_CACHE=0 in every child: every run solves every SDP")
    parser.add_argument("extra", nargs="*", help="more arguments for rcopt design (after --)")
    args = parser.parse_args(argv)

    trees = {"new": HERE}
    if args.old is not None:
        trees["old"] = args.old.resolve()
    runs = {k: {"cold": None, "warm": [], "cpu": [], "codes": [], "metrics": {}, "cert": {},
                "stderr": ""} for k in trees}
    loads = [os.getloadavg()]
    with tempfile.TemporaryDirectory() as caches:
        envs = {}
        for name in trees:
            env = dict(os.environ)
            env["RCOPT_CACHE_DIR"] = str(Path(caches) / name / "rcopt")
            env["MPLCONFIGDIR"] = str(Path(caches) / name / "matplotlib")
            if args.no_sdp_cache:
                env["RCOPT_SDP_CACHE"] = "0"
            envs[name] = env
        for k in range(args.repeat + 1):
            for name, tree in trees.items():
                wall, cpu, code, metrics, cert, err = run_once(args.task, tree, envs[name],
                                                               args.extra)
                r = runs[name]
                if k == 0:
                    r["cold"] = wall
                else:
                    r["warm"].append(wall)
                    r["cpu"].append(cpu)
                r["codes"].append(code)
                r["metrics"], r["cert"], r["stderr"] = metrics, cert, err
                loads.append(os.getloadavg())
    result: dict = {"command": f"rcopt design --task {args.task} --out DIR " + " ".join(args.extra),
                    "sdp_cache": "off" if args.no_sdp_cache else "on"}
    for name, r in runs.items():
        methods = r["metrics"].get("methods", {})
        result[name] = {
            "cold_s": None if r["cold"] is None else round(r["cold"], 2),
            "warm_s": _stats(r["warm"]),
            "warm_cpu_s": _stats(r["cpu"]),
            "exit_codes": r["codes"],
            "in_process_s": {k: round(v, 2) for k, v in r["metrics"].get("timings_s", {}).items()},
            "ipopt_s": {m: (v["design"]["ipopt"] or {}).get("wall_s") for m, v in methods.items()},
            "final_rms_rad": {m: v["final_rms_rad"] for m, v in methods.items()},
            "certified": r["metrics"].get("stability", {}).get("certified"),
            "codegen": (r["metrics"].get("codegen") or {}).get("status"),
            "stage_lines": [line for line in r["stderr"].splitlines() if " done in " in line],
        }
    if "old" in trees:
        old, new = runs["old"], runs["new"]
        result["old_over_new_warm_pairs"] = [
            round(o / n, 2) for o, n in zip(old["warm"], new["warm"], strict=True)]
        result["old_over_new_cold"] = round(old["cold"] / new["cold"], 2)
        rms = {m: v.get("rms_per_trial") for m, v in new["metrics"].get("methods", {}).items()}
        rms_old = {m: v.get("rms_per_trial")
                   for m, v in old["metrics"].get("methods", {}).items()}
        result["max_rel_diff"] = {
            "rms_histories": max_rel_diff(rms_old, rms),
            "certificate": max_rel_diff(old["cert"], new["cert"]),
        }
    result.update(
        load_average_1_5_15=[[round(x, 2) for x in la] for la in (loads[0], loads[-1])],
        load_1min_range=[round(min(la[0] for la in loads), 2),
                         round(max(la[0] for la in loads), 2)],
        cpus=os.cpu_count(), python=platform.python_version(), machine=platform.machine(),
    )
    print(json.dumps(result))
    new = runs["new"]
    slowest = max([new["cold"], *new["warm"]])
    return 0 if slowest < args.limit and all(c == 0 for c in new["codes"]) else 1


if __name__ == "__main__":
    sys.exit(main())
