"""The gradient law's line search with and without its step bound ``[ilc].max_step``
(docs/learning.md, "The gradient law's options").

For painting with the file's plant, a lighter and a heavier one (masses and inertias of both
links scaled), the Euclidean and the preconditioned line search run the same trials without a
bound and with ``max_step = "auto"`` (the largest step the plant condition proves,
:func:`rcopt.learning.plant_symbol.largest_proven_step`). Per run it prints the trials to
1e-5 and 1e-6 rad RMS, the RMS after the last trial, the largest rise from one trial to the
next, how many steps the bound cut, the bound and the time "auto" took to find it (timed
alone, and in mean plant trials of the run), and the plant condition's verdict
(:func:`rcopt.law_comparison.plant_condition`).

    python scripts/line_search_step_bound.py [--trials 80] [--scales 1,0.25,1.3]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from rcopt.errors import DivergenceError, InputError
from rcopt.law_comparison import LEVELS_RAD, plant_condition, trials_to
from rcopt.learning.plant_symbol import gradient_max_step
from rcopt.problem import load_problem, problems_dir
from rcopt.simulation import learning_law, simulate
from rcopt.trial import trial_setup

#: (label, [ilc] changes of the direction)
DIRECTIONS = (
    ("line-search", {"step_rule": "line-search"}),
    ("line-search, model-inverse", {"step_rule": "line-search",
                                    "preconditioner": "model-inverse"}),
)


def _with_plant(spec, scale):
    if scale == 1.0:
        return spec
    r = spec.robot
    return dataclasses.replace(spec, plant=dataclasses.replace(
        spec.plant, masses=tuple(scale * m for m in r.masses),
        inertias=tuple(scale * i for i in r.inertias)))


def _trial_s(sim) -> float:
    """Mean wall time of one plant trial (the updates taken out), s."""
    return float((sim.wall_s - float(np.sum(sim.update_s))) / sim.n_trials)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=80)
    ap.add_argument("--scales", default="1,0.25,1.3",
                    help="plant mass-and-inertia scales (1: the file's plant)")
    args = ap.parse_args()
    base = load_problem(problems_dir() / "painting.toml")
    print(f"load average at the start {os.getloadavg()}")
    head = ("plant", "direction", "max_step", "trials to 1e-5", "trials to 1e-6",
            f"RMS trial {args.trials} (rad)", "largest rise", "steps cut", "bound",
            "'auto' search (s)", "in plant trials", "plant condition")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for scale in (float(s) for s in args.scales.split(",")):
        plant = _with_plant(base, scale)
        for label, direction in DIRECTIONS:
            for bound in (None, "auto"):
                spec = dataclasses.replace(plant, ilc=dataclasses.replace(
                    plant.ilc, law="gradient", max_step=bound, **direction))
                setup = trial_setup(spec)
                try:
                    law = learning_law(setup)
                except InputError as err:  # "auto" without a proven step
                    row = (f"{scale:g} x", label, str(bound), *["-"] * 8,
                           f"no run: {str(err).split(': ', 1)[1][:120]}")
                    print("| " + " | ".join(row) + " |", flush=True)
                    continue
                search = float("nan")
                if bound == "auto":  # the search alone, as learning_law ran it
                    t0 = time.perf_counter()
                    gradient_max_step(spec, *setup.reference_half[:2])
                    search = time.perf_counter() - t0
                cond = plant_condition(law, setup)
                try:
                    sim = simulate(spec, setup=setup, iterations=args.trials, progress=False,
                                   law=law)
                    end = ""
                except DivergenceError as err:
                    sim = err.result  # type: ignore[attr-defined]
                    end = f" (diverged at {err.trial})"  # type: ignore[attr-defined]
                rms = sim.rms_rad
                reach = [trials_to(rms, lv) for lv in LEVELS_RAD]
                rise = float(np.max(rms[1:] / rms[:-1])) if rms.size > 1 else float("nan")
                verdict = (cond.status if cond.status == "not analysed" else
                           ("holds" if cond.holds else "FAILS")
                           + f", sup sigma <= {cond.value:.4f}")
                row = (f"{scale:g} x", label, str(bound),
                       *("-" if t is None else str(t) for t in reach),
                       f"{rms[-1]:.3g}{end}", f"{rise:.4g}",
                       f"{len(sim.steps_clamped)} of {sim.step_sizes.size}",
                       "-" if law.max_step is None else f"{law.max_step:.4g}",
                       *(("-", "-") if bound is None else
                         (f"{search:.2f}", f"{search / _trial_s(sim):.0f}")),
                       verdict)
                print("| " + " | ".join(row) + " |", flush=True)
    print(f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
