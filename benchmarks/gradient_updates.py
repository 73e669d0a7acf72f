"""The gradient law's update against the plant trial it updates, per option, in one process.

For each option of the gradient law (``[ilc].step_rule``, ``preconditioner``,
``adjoint_around``) on painting (and painting_real with ``--tasks``), the file's trials are run
by :func:`rcopt.simulation.simulate` with the law of :func:`rcopt.simulation.learning_law`;
each update is timed (wall and this thread's CPU time), and so is each plant trial (the
compiled rollout, :meth:`rcopt.simulation.ClosedLoopRollout.run`). The ratio update / trial
is printed three ways: of wall times as ``rcopt.law_comparison`` reports it (the median
update over the mean trial, rollout and metrics, the updates taken out), of the rollout's
wall time alone, and of CPU times (``time.thread_time``: what a loaded machine does not
inflate by descheduling; median update over the rollout's mean)::

    python benchmarks/gradient_updates.py --trials 12

The ``uptime`` load averages are printed before and after. The law's build (trial map,
compilation, the first update's power method or Riccati gains) is not in the ratio: the first
update is left out of the medians.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import time

import numpy as np

import rcopt.simulation as simulation
from rcopt.problem import load_problem, problems_dir
from rcopt.simulation import learning_law, simulate
from rcopt.trial import trial_setup

#: The gradient law's options ([ilc] keys).
OPTIONS = (
    ("norm (default)", {}),
    ("line-search", dict(step_rule="line-search")),
    ("conjugate", dict(step_rule="conjugate")),
    ("line-search, model-inverse", dict(step_rule="line-search",
                                        preconditioner="model-inverse")),
    ("conjugate, model-inverse", dict(step_rule="conjugate", preconditioner="model-inverse")),
    ("line-search, model-inverse, first-trial", dict(step_rule="line-search",
                                                     preconditioner="model-inverse",
                                                     adjoint_around="first-trial")),
    ("conjugate, model-inverse, first-trial", dict(step_rule="conjugate",
                                                   preconditioner="model-inverse",
                                                   adjoint_around="first-trial")),
)


class _Timed:
    """The law, with each update's wall and CPU time recorded."""

    def __init__(self, law):
        self.law = law
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def __getattr__(self, name):
        return getattr(self.law, name)

    def update(self, state, trial):
        t0, c0 = time.perf_counter(), time.thread_time()
        out = self.law.update(state, trial)
        self.cpu.append(time.thread_time() - c0)
        self.wall.append(time.perf_counter() - t0)
        return out


def measure(task: str, trials: int) -> list[tuple[str, ...]]:
    """One row per option: update and trial times (ms) and their ratios."""
    base = load_problem(problems_dir() / f"{task}.toml")
    setup = trial_setup(base)
    run = simulation.ClosedLoopRollout.run
    runs_wall: list[float] = []
    runs_cpu: list[float] = []

    def timed_run(self, *args, **kw):
        t0, c0 = time.perf_counter(), time.thread_time()
        out = run(self, *args, **kw)
        runs_cpu.append(time.thread_time() - c0)
        runs_wall.append(time.perf_counter() - t0)
        return out

    rows = []
    simulation.ClosedLoopRollout.run = timed_run
    try:
        for label, keys in OPTIONS:
            spec = dataclasses.replace(base, ilc=dataclasses.replace(base.ilc, law="gradient",
                                                                     **keys))
            s = dataclasses.replace(setup, spec=spec)
            law = _Timed(learning_law(s))
            runs_wall.clear()
            runs_cpu.clear()
            sim = simulate(spec, setup=s, iterations=trials, progress=False, law=law)
            trial = (sim.wall_s - sum(law.wall)) / sim.n_trials
            up_wall, up_cpu = np.median(law.wall[1:]), np.median(law.cpu[1:])
            roll_wall, roll_cpu = np.mean(runs_wall), np.mean(runs_cpu)
            rows.append((task, label, f"{up_wall * 1e3:.3g}", f"{trial * 1e3:.3g}",
                         f"{up_wall / trial:.2f}", f"{roll_wall * 1e3:.3g}",
                         f"{up_wall / roll_wall:.2f}", f"{up_cpu * 1e3:.3g}",
                         f"{roll_cpu * 1e3:.3g}", f"{up_cpu / roll_cpu:.2f}"))
            print(f"  {task}: {label}: update / trial {up_wall / trial:.2f} (wall), "
                  f"{up_cpu / roll_cpu:.2f} (CPU)", flush=True)
    finally:
        simulation.ClosedLoopRollout.run = run
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=12, help="trials per option")
    parser.add_argument("--tasks", default="painting", help="comma-separated problems")
    args = parser.parse_args()
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    rows = []
    for task in args.tasks.split(","):
        rows += measure(task, args.trials)
    cols = ("problem", "gradient law", "update (ms)", "trial (ms)", "update / trial",
            "rollout (ms)", "update / rollout", "update CPU (ms)", "rollout CPU (ms)",
            "update / rollout, CPU")
    print("\n| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print("\nuptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
