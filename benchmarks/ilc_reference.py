#!/usr/bin/env python
"""The ILC reference workload through rcopt's public API (issue 4's speed benchmark).

The workload is benchmarks/ilc_reference.toml: a 2-link point-mass arm (true masses 5 and 3 kg,
nominal 5.5 and 2.7 kg), tanh friction, a repeating disturbance, computed torque, observer B,
the anticipatory learning law with a 10-sample shift, RK4 at 1 ms over 4 s, 80 trials. The
same workload is written by hand in ilc_numpy_rk4.py (the accuracy oracle), ilc_scipy_baseline.py
(solve_ivp RK45, the way a typical user writes it) and ilc_c_loop.py (a C99 loop).

Usage::

    python benchmarks/ilc_reference.py                 # one JSON line: wall_s, per_step_ns, ...
    python benchmarks/ilc_reference.py --compare       # + the scipy baseline and the C loop,
                                                       #   measured in the same run, and ratios

``wall_s`` is the trial loop (rollouts, metrics, learning updates, 80 trials); the one-off build
(CasADi graph, and gcc on a cache miss) is ``build_s``. With ``--repeat R`` the fastest of R
runs is reported; with ``--compare``, rcopt and the C loop run alternately R times (default 5,
the machine may be shared) and both the ratio of the fastest runs and the spread of the
pairwise ratios are reported; the scipy baseline runs once. ``--scipy-trials N`` runs the
baseline for N trials only and scales its time to 80; its first trials are its cheapest (the
held u_l has few jumps yet), so this understates the speed-up. The default runs all 80.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
PROBLEM = HERE / "ilc_reference.toml"


def run(n_trials: int = 80, *, repeat: int = 1) -> dict:
    """Run the workload ``repeat`` times; return the fastest run's benchmark dict."""
    from rcopt import simulate
    from rcopt.problem import load_problem

    spec = load_problem(PROBLEM)
    best = None
    for _ in range(max(1, int(repeat))):
        res = simulate(spec, iterations=n_trials, progress=False)
        if best is None or res.wall_s < best.wall_s:
            best = res
    assert best is not None
    return {
        "benchmark": "rcopt_ilc_reference",
        "wall_s": best.wall_s,
        "per_step_ns": best.per_step_ns,
        "per_trial_s": best.wall_s / n_trials,
        "build_s": best.build_s,
        "backend": best.backend,
        "n_trials": n_trials,
        "n_steps_per_trial": round(best.duration_s / best.sample_time_s),
        "rms_per_trial": best.rms_rad.tolist(),
    }


def compare(n_trials: int = 80, *, repeat: int = 3, scipy_trials: int | None = None) -> dict:
    """rcopt, the scipy baseline and the C loop side by side, in one process."""
    import numpy as np

    sys.path.insert(0, str(HERE))
    import ilc_c_loop
    import ilc_scipy_baseline

    # rcopt and the C loop alternate, so that a change in the machine's load hits both
    ours_runs, c_runs = [], []
    for _ in range(max(1, repeat)):
        ours_runs.append(run(n_trials))
        c_runs.append(ilc_c_loop.run(n_trials))
    ours = min(ours_runs, key=lambda d: d["wall_s"])
    c = min(c_runs, key=lambda d: d["wall_s"])
    pair_ratios = [o["wall_s"] / cc["wall_s"] for o, cc in zip(ours_runs, c_runs, strict=True)]
    k = n_trials if scipy_trials is None else min(int(scipy_trials), n_trials)
    sp = ilc_scipy_baseline.run(k)
    sp_wall_80 = sp["wall_s"] * n_trials / k
    r_ours = np.asarray(ours["rms_per_trial"])
    return {
        **ours,
        "c_loop": {"wall_s": c["wall_s"], "per_step_ns": c["per_step_ns"]},
        "scipy": {
            "wall_s": sp_wall_80,
            "measured_trials": k,
            "per_step_ns": sp["per_step_ns"],
            "rtol": sp["rtol"],
            "atol": sp["atol"],
            "max_step": sp["max_step"],
        },
        "speedup_vs_scipy": sp_wall_80 / ours["wall_s"],
        "ratio_to_c_loop": ours["wall_s"] / c["wall_s"],
        "ratio_to_c_loop_per_pair": {
            "min": min(pair_ratios),
            "median": float(np.median(pair_ratios)),
            "max": max(pair_ratios),
            "pairs": len(pair_ratios),
        },
        "max_rel_rms_diff_vs_c_loop": float(
            np.max(np.abs(r_ours / np.asarray(c["rms_per_trial"]) - 1))
        ),
        "max_rel_rms_diff_vs_scipy": float(
            np.max(np.abs(r_ours[:k] / np.asarray(sp["rms_per_trial"]) - 1))
        ),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "python": platform.python_version(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=80)
    ap.add_argument("--repeat", type=int, default=1, help="report the fastest of R runs")
    ap.add_argument("--compare", action="store_true", help="also run the scipy and C baselines")
    ap.add_argument("--scipy-trials", type=int, default=None, help="scipy trials to measure")
    args = ap.parse_args(argv)
    if args.compare:
        out = compare(args.trials, repeat=max(args.repeat, 5), scipy_trials=args.scipy_trials)
    else:
        out = run(args.trials, repeat=args.repeat)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
