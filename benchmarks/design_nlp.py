#!/usr/bin/env python
"""Benchmark of the reference-design NLP (issue 14, item 2): IPOPT time per method.

For each variant, task and placement, a fresh interpreter designs the reference of every
method (``rcopt.trajectory.design_reference``) and reports per method IPOPT's wall time
(``solver.wall_s``, all limit rounds) and CPU time (of the IPOPT calls, for "optimized"
with those of its two starting points), IPOPT's iterations, the wall time of the design
(``wall_s``: building the NLP, IPOPT, the dense checks; for "optimized" without its
starting points), the process CPU time of the whole call (for "optimized" with its two
starting points), for "optimized" the CPU time of the IPOPT calls and of the NLP builds with
moving knots alone (``ipopt_free_cpu_s``, ``build_free_cpu_s``), the objective and the dense
limit ratio. The variants run in turn, round
after round, so that they see the same load; the table has the medians over the rounds.

Variants (``--variants``, any of):

- ``old``: a copy of another rcopt tree (``--old``, e.g. main before this change) as it is;
- ``old-expand``: that copy with ``expand=True`` added to its ``casadi.nlpsol`` call;
- ``mx``, ``sx``: this tree with the NLP evaluated by CasADi's MX virtual machine or
  expanded to SX as one graph (``rcopt.trajectory._NLP_EVALUATION`` for fixed and moving
  knots alike);
- ``sx-whole``: this tree with MX for fixed knots and, for moving knots, the NLP expanded to
  SX as one graph with CasADi's own derivatives (``expand=True``), rebuilt in each
  tightening round that adds extra limit points (as before the block derivatives);
- ``default``: this tree as shipped (MX for fixed knots, SX for moving knots with the
  derivatives assembled per constraint block, ``rcopt.trajectory._block_solver``, re-used by
  the tightening rounds; moving knots with the coefficients as variables under the spline's
  local equations, tightening rounds warm-started);
- ``jit``: this tree's SX NLP compiled by CasADi's own JIT (gcc, ``-O0``) at every build;
- ``lbfgs``: this tree with IPOPT's limited-memory quasi-Newton Hessian instead of the exact
  one for moving knots (``ipopt.hessian_approximation = "limited-memory"``);
- ``previous``: this tree with the moving-knot tightening rounds as before 2026-12-16 22:00
  UTC: IPOPT's warm start from the last multipliers (``warm_start_init_point``, barrier 1e-3,
  pushes 1e-9) and no extra limit points from the fixed starting design
  (``rcopt.trajectory._WARM_ROUND``, ``_START_PROBES``);
- ``ipopt:KEY=VALUE+KEY=VALUE``: this tree with those IPOPT options for every knot-moving
  solve (``ipopt1:`` for the first one only, not the tightening rounds), e.g.
  ``ipopt:mumps_permuting_scaling=0+mumps_scaling=0`` or ``ipopt1:mu_init=0.01``;
- ``mu4``: this tree with the moving-knot tightening rounds as before 2026-12-17 01:40 UTC:
  barrier 1e-4 and IPOPT's default pushes into the bounds (1e-2) instead of 1e-6 and 1e-6
  (``rcopt.trajectory._WARM_ROUND``);
- ``cse``: this tree with the knot-moving NLP's expanded terms through CasADi's common
  subexpression elimination before their derivatives (``rcopt.trajectory._CSE_TERMS``; not
  shipped: it changes IPOPT's path).

With ``--simulate`` each design's reference also runs the problem's simulation
(``rcopt.simulation.simulate``, the problem's trials) and the JSON gets its RMS error of the
first and last trial; the knot times are in the JSON too, and the end compares every variant's
with the first's (J, knots, RMS: relative differences).

Usage::

    cp -r <main>/rcopt /tmp/rcopt_old/rcopt
    python benchmarks/design_nlp.py --old /tmp/rcopt_old --rounds 3 \\
        --variants old,old-expand,mx,sx,default --placements nonuniform,optimized

The URDF task (``--tasks ur5_painting``) runs with this tree's variants only (main before the
design NLP for n joints refused it).

Prints one JSON line per run and a Markdown table of the medians at the end.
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

ROOT = Path(__file__).resolve().parents[1]


def worker(
    variant: str, task: str, placement: str, methods: Sequence[str], sim: bool = False
) -> None:
    """Design every method in this process and print the per-method figures as JSON."""
    import casadi as ca

    if variant in ("old-expand", "jit"):
        extra = {"expand": True}
        if variant == "jit":
            extra.update(jit=True, compiler="shell", jit_options={"flags": ["-O0"]})
        nlpsol = ca.nlpsol

        def patched(name, solver, nlp, opts=None):  # noqa: ANN001, ANN202
            return nlpsol(name, solver, nlp, {**(opts or {}), **extra})

        ca.nlpsol = patched
    from rcopt import trajectory
    from rcopt.problem import load_problem

    if variant in ("mx", "sx"):
        trajectory._NLP_EVALUATION = {"fixed": variant, "free": variant}
    elif variant == "sx-whole":
        trajectory._NLP_EVALUATION = {"fixed": "mx", "free": "sx"}
    elif variant == "lbfgs":
        inner = trajectory._nlpsol
        trajectory._NLP_EVALUATION = {"fixed": "mx", "free": "sx"}

        def quasi_newton(name, nlp, opts, *, free):  # noqa: ANN001, ANN202
            if free:
                opts = {**opts, "ipopt.hessian_approximation": "limited-memory"}
            return inner(name, nlp, opts, free=free)

        trajectory._nlpsol = quasi_newton
    elif variant == "jit":
        trajectory._NLP_EVALUATION = {"fixed": "mx", "free": "mx"}  # expanded by the patch
    elif variant == "previous":
        trajectory._WARM_ROUND = {
            "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_init": 1e-3,
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_slack_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
        }
        trajectory._START_PROBES = False
    elif variant == "cse":
        trajectory._CSE_TERMS = True
    elif variant == "mu4":
        trajectory._WARM_ROUND = {"ipopt.mu_init": 1e-4}
    elif variant.startswith(("ipopt:", "ipopt1:")):
        # IPOPT options for the knot-moving solves (ipopt1: the first one only), "k=v+k=v"
        first_only = variant.startswith("ipopt1:")
        extra_ipopt = {}
        for kv in variant.split(":", 1)[1].split("+"):
            k, v = kv.split("=")
            for cast in (int, float, str):
                try:
                    extra_ipopt["ipopt." + k] = cast(v)
                    break
                except ValueError:
                    pass
        blocks = trajectory._block_solver

        def with_options(name, x, p, f, g, keys, opts, derivatives):  # noqa: ANN001, ANN202
            if not (first_only and "ipopt.mu_init" in opts):
                opts = {**opts, **extra_ipopt}
            return blocks(name, x, p, f, g, keys, opts, derivatives)

        trajectory._block_solver = with_options
    # CPU s of the IPOPT calls and of the NLP builds, each split into fixed and moving knots
    cpu = {"ipopt": 0.0, "ipopt_free": 0.0, "build_free": 0.0}
    # per knot-moving solve: iterations, IPOPT CPU s, of which the callbacks' CPU s
    solves: list[list[float]] = []
    solve = trajectory._DesignNLP.solve
    build = trajectory._DesignNLP.__init__

    def timed(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        c = time.process_time()
        r = solve(self, *a, **k)
        dt = time.process_time() - c
        cpu["ipopt"] += dt
        if self.free_knots:
            cpu["ipopt_free"] += dt
            st = r[2]
            callbacks = sum(v for k, v in st.items() if k.startswith("t_proc_nlp_"))
            solves.append([int(st.get("iter_count", 0)), dt, callbacks])
        return r

    def timed_build(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        c = time.process_time()
        build(self, *a, **k)
        if self.free_knots:
            cpu["build_free"] += time.process_time() - c

    trajectory._DesignNLP.solve = timed
    trajectory._DesignNLP.__init__ = timed_build
    spec = load_problem(ROOT / "rcopt" / "problems" / f"{task}.toml")
    out = {}
    for method in methods:
        c0, t0 = time.process_time(), time.perf_counter()
        cpu.update(dict.fromkeys(cpu, 0.0))
        solves.clear()
        d = trajectory.design_reference(spec, method, placement=placement)
        out[method] = {
            "ipopt_s": d.solver.wall_s,
            "ipopt_cpu_s": cpu["ipopt"],
            "ipopt_free_cpu_s": cpu["ipopt_free"],
            "build_free_cpu_s": cpu["build_free"],
            "iterations": d.solver.iterations,
            "limit_rounds": d.solver.limit_rounds,
            "design_s": d.wall_s,
            "call_cpu_s": time.process_time() - c0,
            "call_wall_s": time.perf_counter() - t0,
            "J": d.objective.total,
            "max_limit_ratio": d.max_limit_ratio,
            "waypoint_error_m": d.objective.max_waypoint_error_m,
            "success": d.solver.success,
            "knots": [float(t) for t in d.knot_times],
            "solves": [list(x) for x in solves],
        }
        if sim:
            from rcopt.simulation import simulate

            r = simulate(spec, reference=d.trajectory, progress=False)
            out[method]["rms_first_rad"] = float(r.rms_rad[0])
            out[method]["rms_last_rad"] = float(r.rms_rad[-1])
    print(json.dumps(out))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", default="/tmp/rcopt_old", help="folder holding the old rcopt/")
    parser.add_argument("--variants", default="old,old-expand,mx,sx,default")
    parser.add_argument("--tasks", default="painting")
    parser.add_argument("--placements", default="nonuniform,optimized")
    parser.add_argument("--methods", default="cubic,improved,quintic")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--simulate", action="store_true",
                        help="also simulate each design's reference (RMS of the trials)")
    parser.add_argument("--worker", nargs=3, metavar=("VARIANT", "TASK", "PLACEMENT"))
    args = parser.parse_args(argv)
    methods = args.methods.split(",")
    if args.worker:
        worker(*args.worker, methods, args.simulate)
        return 0
    runs: dict[tuple[str, str, str], list[dict]] = {}
    load = [os.getloadavg()]
    for _ in range(args.rounds):
        for task in args.tasks.split(","):
            for placement in args.placements.split(","):
                for variant in args.variants.split(","):
                    env = dict(os.environ)
                    tree = args.old if variant.startswith("old") else str(ROOT)
                    env["PYTHONPATH"] = tree
                    cmd = [sys.executable, str(Path(__file__).resolve()), "--methods",
                           args.methods, *(["--simulate"] if args.simulate else []),
                           "--worker", variant, task, placement]
                    proc = subprocess.run(cmd, capture_output=True, text=True, env=env,
                                          check=False, cwd=tree)
                    if proc.returncode != 0:
                        sys.stderr.write(proc.stderr[-2000:])
                        return 1
                    res = json.loads(proc.stdout.strip().splitlines()[-1])
                    runs.setdefault((task, placement, variant), []).append(res)
                    print(json.dumps({"task": task, "placement": placement,
                                      "variant": variant, **res}), flush=True)
                    load.append(os.getloadavg())
    print()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, Python "
          f"{platform.python_version()}; load average (1 min) during the runs: "
          f"{min(x[0] for x in load):.1f}-{max(x[0] for x in load):.1f}; "
          f"medians of {args.rounds} rounds")
    print()
    print("| task | placement | variant | method | IPOPT wall s | IPOPT CPU s | "
          "IPOPT CPU s, moving knots | build CPU s, moving knots | iterations | "
          "design wall s | CPU s of the call | wall s of the call | J | max_limit_ratio | "
          "waypoint error m |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    keys = ("ipopt_s", "ipopt_cpu_s", "ipopt_free_cpu_s", "build_free_cpu_s", "iterations",
            "design_s", "call_cpu_s", "call_wall_s")
    for (task, placement, variant), rs in runs.items():
        for m in methods:
            med = {k: statistics.median(r[m].get(k, float("nan")) for r in rs) for k in keys}
            last = rs[-1][m]
            print(f"| {task} | {placement} | {variant} | {m} | {med['ipopt_s']:.3f} | "
                  f"{med['ipopt_cpu_s']:.3f} | {med['ipopt_free_cpu_s']:.3f} | "
                  f"{med['build_free_cpu_s']:.2f} | "
                  f"{med['iterations']:.0f} | {med['design_s']:.2f} | "
                  f"{med['call_cpu_s']:.2f} | {med['call_wall_s']:.2f} | {last['J']:.10g} | "
                  f"{last['max_limit_ratio']:.9g} | "
                  f"{last.get('waypoint_error_m', float('nan')):.2g} |")
    if any(r[m].get("solves") for rs in runs.values() for r in rs for m in methods):
        print()
        print("Knot-moving solves (first, then each tightening round; medians over the rounds): "
              "iterations, IPOPT CPU s, of which the callbacks (IPOPT's t_proc_nlp_*) and the "
              "rest (MUMPS and IPOPT's own work)")
        print()
        print("| task | variant | method | iterations per solve | IPOPT CPU s per solve | "
              "callbacks CPU s | rest CPU s | callbacks share |")
        print("|---|---|---|---|---|---|---|---|")
        for (task, _placement, variant), rs in runs.items():
            for m in methods:
                per = [r[m].get("solves", []) for r in rs]
                if not per[-1] or any(len(x) != len(per[-1]) for x in per):
                    continue
                med = [[statistics.median(x[i][j] for x in per) for j in range(3)]
                       for i in range(len(per[-1]))]
                cpu_s = sum(x[1] for x in med)
                cb = sum(x[2] for x in med)
                print(f"| {task} | {variant} | {m} | {' + '.join(f'{x[0]:.0f}' for x in med)} | "
                      f"{' + '.join(f'{x[1]:.2f}' for x in med)} | {cb:.2f} | "
                      f"{cpu_s - cb:.2f} | {cb / cpu_s:.0%} |")
    variants = args.variants.split(",")
    if len(variants) > 1:
        print()
        print(f"Against {variants[0]} (last round): relative differences")
        print()
        print("| task | placement | variant | method | J | knot times (max abs, s) | "
              "RMS first trial | RMS last trial |")
        print("|---|---|---|---|---|---|---|---|")
        for (task, placement, variant), rs in runs.items():
            ref = runs.get((task, placement, variants[0]))
            if variant == variants[0] or not ref:
                continue
            for m in methods:
                a, b = ref[-1][m], rs[-1][m]
                dk = (max(abs(x - y) for x, y in zip(a["knots"], b["knots"], strict=True))
                      if len(a.get("knots", ())) == len(b.get("knots", ())) else float("nan"))
                rel = {k: (b[k] - a[k]) / abs(a[k]) if k in a and k in b else float("nan")
                       for k in ("J", "rms_first_rad", "rms_last_rad")}
                print(f"| {task} | {placement} | {variant} | {m} | {rel['J']:+.2e} | {dk:.2e} | "
                      f"{rel['rms_first_rad']:+.2e} | {rel['rms_last_rad']:+.2e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
