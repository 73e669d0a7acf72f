#!/usr/bin/env python
"""Benchmark of ``rcopt verify --task painting`` (issue 14: under 2 s warm).

Runs the command end to end in a fresh interpreter (imports, model, three LMIs solved by
Clarabel and re-checked in numpy, the lifted ILC analysis over N = 6000 samples, and writing
certificate.json, stability.md and the figure), ``--repeat`` times, and prints one JSON line
with the wall times, the CPU time of each child (user + sys, which the load of a shared
machine inflates much less than the wall time), and the in-process breakdown from
``certificate.json``. Each tree has a cache folder of its own (``$RCOPT_CACHE_DIR``, empty at
the start): its first run is *cold* (every SDP solved by Clarabel), the later ones *warm*
(Clarabel's answers from the SDP solution cache, every P re-checked in numpy as always);
``wall_s`` and ``cpu_s`` are of the warm runs, ``cold_wall_s`` and ``cold_cpu_s`` of the first.
It also times the imports alone (``python -c "import rcopt.cli"``, and
with matplotlib's Agg canvas, which the figure needs).

With ``--old DIR`` (another rcopt tree, e.g. ``git archive main rcopt problems | tar -x -C
/tmp/rcopt_old``) the old and the new tree alternate in one run, so that their ratio is
measured under the same load, and the certificates are compared number by number (alpha,
gamma, P, the re-check's eigenvalues, the ILC norms, and the plant's decay and gain LMIs: alpha,
mu, P and the error bounds), for the cold and for the last warm run.

``--no-sdp-cache`` runs every child with ``RCOPT_SDP_CACHE=0``: every run solves every SDP
(as after an edit of the gains, the plant or the reference), the goal of issue 14 item 4.

The figure: ``rcopt verify --out`` of the new tree draws it in a process of its own
(:mod:`rcopt._verify_figure`) when a core is free as it starts, else in process; the child
waits for that process, so its CPU time is in the child's (``RUSAGE_CHILDREN`` counts every
descendant waited for). ``--figure process`` / ``--figure in-process`` run the new tree's
children with ``RCOPT_FIGURE_PROCESS=1`` / ``0`` (always / never the process; default
``auto``, the tree's own choice).

``--bytecode``: with ``PYTHONDONTWRITEBYTECODE`` set (as in some shells and CI), every child
compiles rcopt's modules from source on every run (0.1-0.2 s of CPU); with this flag each tree's
children keep their bytecode in a folder of their own (``PYTHONPYCACHEPREFIX``, the first run
writes it), as an installed package runs. Default: the environment as it is.

``--scale`` also times :func:`rcopt.ilc_convergence.ilc_convergence` alone for growing N.

Usage::

    python benchmarks/verify_painting.py --repeat 5 [--old /tmp/rcopt_old] [--no-sdp-cache]
        [--figure {auto,process,in-process}] [--bytecode] [--scale] [--limit 10]

(``--repeat`` counts the warm runs, after the cold one.)

Exit code 1 when the slowest run exceeds ``--limit`` seconds or a run is not certified.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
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


#: Extra environment of every child (``--no-sdp-cache`` sets ``RCOPT_SDP_CACHE=0``).
CHILD_ENV: dict[str, str] = {}

#: Extra environment of the new tree's children (``--figure``).
NEW_ENV: dict[str, str] = {}

#: ``--bytecode``: tree -> its children's bytecode folder (``PYTHONPYCACHEPREFIX``).
PYCACHE: dict[Path, Path] = {}


def timed(cmd: list[str], tree: Path,
          cache: Path | None = None) -> tuple[float, float, subprocess.CompletedProcess]:
    """Wall and CPU time (user + sys) of one child process that imports rcopt from ``tree``.

    The child runs in an empty directory: ``python -m`` and ``python -c`` put the working
    directory first on ``sys.path``, ahead of ``PYTHONPATH``.
    """
    env = dict(os.environ, PYTHONPATH=str(tree), **CHILD_ENV)
    if tree == HERE:
        env.update(NEW_ENV)
    if tree in PYCACHE:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(PYCACHE[tree])
    if cache is not None:
        env["RCOPT_CACHE_DIR"] = str(cache)
    with tempfile.TemporaryDirectory() as cwd:
        c0, t0 = _child_cpu(), time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env, cwd=cwd)
        return time.perf_counter() - t0, _child_cpu() - c0, proc


#: With ``--no-out``: the command as issue 14 item 4 writes it (no folder, no figure).
NO_OUT: list[bool] = [False]


def _summary_without_times(text: str) -> str:
    """The printed summary with its elapsed times taken out (they differ from run to run)."""
    return re.sub(r"\d+(\.\d+)? s\b", "T s", text)


def run_once(task: str, tree: Path, cache: Path) -> tuple[float, float, int, dict]:
    """Wall time, CPU time, exit code and certificate of one ``rcopt verify`` run (with
    ``--no-out``, the certificate is the printed summary, times taken out)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "verify"
        cmd = [sys.executable, "-m", "rcopt", "verify", "--task", task]
        if not NO_OUT[0]:
            cmd += ["--out", str(out)]
        wall, cpu, proc = timed(cmd, tree, cache)
        cert = {}
        if NO_OUT[0]:
            cert = {"summary": _summary_without_times(proc.stdout)}
        elif (out / "certificate.json").exists():
            cert = json.loads((out / "certificate.json").read_text())
        if proc.returncode not in (0, 1):
            sys.stderr.write(proc.stderr)
        return wall, cpu, proc.returncode, cert


def import_times(tree: Path) -> dict[str, float]:
    """Wall and CPU time of the imports alone (a fresh interpreter each)."""
    out = {}
    for name, code in (
        ("python", "pass"),
        ("rcopt.cli", "import rcopt.cli"),
        (
            "rcopt.cli+matplotlib",
            "import rcopt.cli, matplotlib.figure, matplotlib.backends.backend_agg",
        ),
    ):
        wall, cpu, _ = timed([sys.executable, "-c", code], tree)
        out[f"{name}_wall_s"], out[f"{name}_cpu_s"] = round(wall, 3), round(cpu, 3)
    return out


def compare(old: dict, new: dict) -> dict[str, float]:
    """Largest relative difference of the certificates' numbers, per section."""
    import numpy as np

    def rel(a, b) -> float:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))

    out = {}
    for k in ("decay", "gain_block", "gain_full"):
        o, n = old[k], new[k]
        out[f"{k}_P"] = rel(n["P"], o["P"])
        value = "alpha_per_s" if k == "decay" else "gamma"
        out[f"{k}_{value}"] = rel(n[value], o[value])
        ver = ("max_eig_proven", "max_eig_dense", "P_condition")
        out[f"{k}_verification"] = max(rel(n["verification"][v], o["verification"][v]) for v in ver)
    out["ilc_norm"] = max(
        rel(jn["norm"], jo["norm"])
        for jn, jo in zip(new["ilc"]["joints"], old["ilc"]["joints"], strict=True)
    )
    po, pn = old.get("plant") or {}, new.get("plant") or {}
    for part, keys in (("decay", ("alpha_per_s", "P")),
                       ("gain", ("alpha_per_s", "mu", "P", "error_bound_rad",
                                 "rate_error_bound_rad_s"))):
        if po.get(part) and pn.get(part):
            out[f"plant_{part}"] = max(rel(pn[part][k], po[part][k]) for k in keys)
    return out


def scale(horizons: Sequence[float]) -> list[dict]:
    """Time the lifted ILC analysis alone (painting gains, Delta = 1 ms and 5 ms + 20 Hz Q)."""
    from rcopt.ilc_convergence import ilc_convergence

    rows = []
    for T in horizons:
        for delta, fc in ((1, None), (5, 20.0)):
            t0 = time.perf_counter()
            r = ilc_convergence(
                100,
                20,
                100,
                20,
                sample_time_s=1e-3,
                duration_s=T,
                Delta_s=delta * 1e-3,
                q_filter_cutoff_hz=fc,
            )
            j = r.joints[0]
            rows.append(
                {
                    "N": r.n_samples,
                    "delta": delta,
                    "q_filter_hz": fc,
                    "seconds": round(time.perf_counter() - t0, 3),
                    "norm": round(j.norm, 6),
                    "rho": None if j.rho is None else round(j.rho, 6),
                    "rho_method": j.rho_method,
                    "verdict": r.verdict,
                }
            )
    return rows


def _stats(xs: list[float]) -> dict[str, float]:
    return {
        "min": round(min(xs), 3),
        "median": round(statistics.median(xs), 3),
        "max": round(max(xs), 3),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="painting", help="task name or problem file")
    parser.add_argument("--repeat", type=int, default=3,
                        help="number of warm end-to-end runs (after one cold run)")
    parser.add_argument("--limit", type=float, default=10.0, help="time limit per run, s")
    parser.add_argument("--old", type=Path, help="another rcopt tree to run side by side")
    parser.add_argument("--scale", action="store_true", help="also time the ILC analysis vs N")
    parser.add_argument("--no-sdp-cache", action="store_true",
                        help="RCOPT_SDP_CACHE=0 in every child: every run solves every SDP")
    parser.add_argument("--figure", choices=("auto", "process", "in-process"), default="auto",
                        help="the new tree's figure: its own choice, always in a process of its "
                        "own (RCOPT_FIGURE_PROCESS=1), or in the verify process (=0)")
    parser.add_argument("--bytecode", action="store_true",
                        help="each tree's children keep their bytecode (PYTHONPYCACHEPREFIX)")
    parser.add_argument("--no-out", action="store_true",
                        help="run `rcopt verify --task T` without --out (no folder, no figure), "
                        "the command of issue 14 item 4; the printed summaries are compared")
    args = parser.parse_args(argv)
    NO_OUT[0] = args.no_out
    if args.no_sdp_cache:
        CHILD_ENV["RCOPT_SDP_CACHE"] = "0"
    if args.figure != "auto":
        NEW_ENV["RCOPT_FIGURE_PROCESS"] = "1" if args.figure == "process" else "0"

    trees = {"new": HERE}
    if args.old is not None:
        trees["old"] = args.old.resolve()
    runs: dict[str, dict[str, list]] = {
        k: {"wall": [], "cpu": [], "codes": [], "cold": []} for k in trees}
    certs: dict[str, dict] = {}
    cold_certs: dict[str, dict] = {}
    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as caches:
        if args.bytecode:
            PYCACHE.update({tree: Path(caches) / f"pycache-{name}"
                            for name, tree in trees.items()})
        for k in range(args.repeat + 1):
            for name, tree in trees.items():
                wall, cpu, code, cert = run_once(args.task, tree, Path(caches) / name)
                if k == 0:
                    runs[name]["cold"] = [wall, cpu]
                    cold_certs[name] = cert
                else:
                    runs[name]["wall"].append(wall)
                    runs[name]["cpu"].append(cpu)
                runs[name]["codes"].append(code)
                certs[name] = cert
                loads.append(os.getloadavg()[0])
        PYCACHE.clear()  # the folders go with ``caches``; the import times below compile
    result: dict = {"command": f"rcopt verify --task {args.task}"
                    + ("" if args.no_out else " --out DIR"),
                    "warm_runs": args.repeat,
                    "sdp_cache": "off" if args.no_sdp_cache else "on",
                    "figure": args.figure,
                    "bytecode": "kept per tree" if args.bytecode else "as the environment"}
    for name in trees:
        cert = certs[name]
        result[name] = {
            "cold_wall_s": round(runs[name]["cold"][0], 2),
            "cold_cpu_s": round(runs[name]["cold"][1], 2),
            "wall_s": _stats(runs[name]["wall"]),
            "cpu_s": _stats(runs[name]["cpu"]),
            "exit_codes": runs[name]["codes"],
            "in_process_s": {k: round(v, 3) for k, v in cert.get("timings_s", {}).items()},
            "cold_in_process_s": {
                k: round(v, 3) for k, v in cold_certs[name].get("timings_s", {}).items()},
            "imports": import_times(trees[name]),
            "gamma_block": cert.get("gain_block", {}).get("gamma"),
            "gamma_full": cert.get("gain_full", {}).get("gamma"),
            "alpha_per_s": cert.get("decay", {}).get("alpha_per_s"),
            "ilc_verdict": cert.get("ilc", {}).get("verdict"),
        }
    if "old" in trees:
        pairs = [o / n for o, n in zip(runs["old"]["wall"], runs["new"]["wall"], strict=True)]
        result["old_over_new_wall_pairs"] = [round(p, 2) for p in pairs]
        result["old_over_new_cpu_median"] = round(
            statistics.median(runs["old"]["cpu"]) / statistics.median(runs["new"]["cpu"]), 2
        )
        if args.no_out:  # the same printed certificate, digit for digit (times aside)
            result["same_summary"] = certs["old"] == certs["new"]
            result["same_summary_cold"] = cold_certs["old"] == cold_certs["new"]
        else:
            result["max_rel_diff"] = compare(certs["old"], certs["new"])
            result["max_rel_diff_cold"] = compare(cold_certs["old"], cold_certs["new"])
    result.update(
        load_1min=[round(min(loads), 2), round(max(loads), 2)],
        python=platform.python_version(),
        machine=platform.machine(),
        cpus=os.cpu_count(),
    )
    if args.scale:
        result["ilc_scale"] = scale([1.0, 4.0, 6.0, 16.0, 32.0, 40.0])
    print(json.dumps(result))
    new = runs["new"]
    return 0 if max(new["wall"]) < args.limit and all(c == 0 for c in new["codes"]) else 1


if __name__ == "__main__":
    sys.exit(main())
