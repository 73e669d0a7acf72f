"""Nanoseconds per step of the generated C controller, measured by the package's own benchmark.

Generates the package of a task (``rcopt.codegen.write_package``), builds it with its Makefile
(gcc -std=c99 -Wall -Wextra -Werror -O2), runs ``rcopt_example --bench`` several times (each
run reports the fastest of 5 passes over the trial), and prints the numbers that
docs/benchmarks.md and docs/codegen.md record: ns per step, stack use of one step
(gcc -fstack-usage), RMS errors of the example against the Python loop and rcopt simulate.

    python benchmarks/controller_step.py [--task painting] [--iterations 5] [--runs 5]
"""

from __future__ import annotations

import argparse
import platform
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

from rcopt.codegen import require_compiler, run_example, write_package
from rcopt.problem import load_problem, resolve_task


def stack_usage(package: Path, cc: str) -> dict[str, int]:
    """Bytes of stack per function of the controller (gcc -fstack-usage, same flags)."""
    usage: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for src in ("rcopt_controller.c", "rcopt_controller_casadi.c"):
            subprocess.run(
                [cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-fstack-usage", "-c",
                 str(package / src), "-o", str(Path(tmp) / (src + ".o"))],
                check=True, cwd=tmp,
            )
            su = Path(tmp) / (Path(src).stem + ".c.su")
            if not su.exists():
                su = next(Path(tmp).glob(Path(src).stem + "*.su"))
            for line in su.read_text().splitlines():
                parts = line.split()
                usage[parts[0].split(":")[-1]] = int(parts[1])
    return usage


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="painting")
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--runs", type=int, default=5, help="runs of `rcopt_example --bench`")
    ap.add_argument("--passes", type=int, default=200, help="passes over the trial per run")
    args = ap.parse_args(argv)

    cc = require_compiler()
    spec = load_problem(resolve_task(args.task))
    with tempfile.TemporaryDirectory(prefix="rcopt-bench-") as tmp:
        pkg = Path(tmp) / "pkg"
        res = write_package(spec, pkg, iterations=args.iterations)
        make = shutil.which("make")
        if make is None:
            print("make not found", file=sys.stderr)
            return 2
        proc = subprocess.run([make], cwd=pkg, capture_output=True, text=True)
        if proc.returncode != 0 or "warning" in (proc.stdout + proc.stderr).lower():
            print(proc.stdout + proc.stderr, file=sys.stderr)
            return 1
        exe = pkg / "rcopt_example"
        ns = []
        for _ in range(args.runs):
            out = subprocess.run([str(exe), "--bench", str(args.passes)], capture_output=True,
                                 text=True, check=True).stdout
            ns.append(float(re.search(r"controller step: (\S+) ns", out).group(1)))
        rms_c = run_example(exe, 1)[0]
        rms_cont = run_example(exe, continuous=True)[0]
        stack = stack_usage(pkg, cc)
        cc_version = subprocess.run([cc, "--version"], capture_output=True,
                                    text=True).stdout.splitlines()[0]
        n_samples = res.n_samples
    ns.sort()
    print(f"task {spec.task.name}, trial {res.trial}, {n_samples} samples, h = "
          f"{spec.simulation.sample_time_s} s; {platform.machine()}, {cc_version}, "
          f"CasADi {ca.__version__}")
    print(f"controller step (fastest of 5 passes per run, {args.runs} runs): min {ns[0]:.1f} ns, "
          f"median {ns[len(ns) // 2]:.1f} ns, max {ns[-1]:.1f} ns")
    print(f"stack: rcopt_controller_step {stack.get('rcopt_controller_step')} B, "
          f"generated rcopt_ctl_step {stack.get('rcopt_ctl_step')} B, "
          f"rcopt_ilc_update {stack.get('rcopt_ilc_update')} B")
    m = res.memory
    print(f"memory: const tables {m.tables} B, step work {m.step_work} B, controller state "
          f"{m.controller_state} B, learning buffers {m.learning} B")
    print(f"RMS trial {res.trial}: C example {rms_c:.17g}, Python loop {res.rms_sampled_rad:.17g} "
          f"(rel {abs(rms_c - res.rms_sampled_rad) / res.rms_sampled_rad:.2g})")
    print(f"RMS trial {res.trial}: C --continuous {rms_cont:.17g}, rcopt simulate "
          f"{res.rms_continuous_rad:.17g} "
          f"(rel {abs(rms_cont - res.rms_continuous_rad) / res.rms_continuous_rad:.2g})")
    print(f"sampled-data vs continuous-time: "
          f"{(res.rms_sampled_rad - res.rms_continuous_rad) / res.rms_continuous_rad:+.3%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
