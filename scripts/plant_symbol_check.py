"""The model-based laws' proven plant condition against the simulator (docs/learning.md).

For painting variants (law, step, plant scale) it prints the proven long-horizon bound
(:func:`rcopt.learning.plant_symbol.plant_symbol_condition`) and the RMS error of a run of the
simulator with that law: a certified case should converge over many trials, a refused one
should show growth.

    python scripts/plant_symbol_check.py [--trials 200]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from rcopt.errors import DivergenceError
from rcopt.law_comparison import plant_condition
from rcopt.problem import load_problem, problems_dir
from rcopt.simulation import learning_law, simulate
from rcopt.trial import trial_setup

#: (label, [ilc] changes, plant mass-and-inertia scale or None for the file's plant, trials)
CASES = (
    ("gradient phi = 1, the file's plant", {"law": "gradient"}, None, 1.0),
    ("gradient phi = 1, plant 0.6 x the model", {"law": "gradient"}, 0.6, 1.0),
    ("gradient phi = 1.5, plant 0.6 x the model", {"law": "gradient", "step_fraction": 1.5},
     0.6, 0.25),
    ("norm-optimal (the file's schedule), the file's plant", {"law": "norm-optimal"}, None,
     1.0),
    ("norm-optimal (the file's schedule), plant 1.3 x the model", {"law": "norm-optimal"},
     1.3, 1.0),
    ("norm-optimal, g = 1 throughout, plant 0.55 x the model",
     {"law": "norm-optimal", "relaxation_final": 1.0}, 0.55, 1.0),
    ("norm-optimal, g = 1 throughout, plant 0.4 x the model",
     {"law": "norm-optimal", "relaxation_final": 1.0}, 0.4, 0.2),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200, help="trials of a certified case")
    args = ap.parse_args()
    base = load_problem(problems_dir() / "painting.toml")
    print(f"load average {os.getloadavg()}")
    for label, ilc, scale, fraction in CASES:
        spec = dataclasses.replace(base, ilc=dataclasses.replace(base.ilc, **ilc))
        if scale is not None:
            r = spec.robot
            spec = dataclasses.replace(spec, plant=dataclasses.replace(
                spec.plant, masses=tuple(scale * m for m in r.masses),
                inertias=tuple(scale * i for i in r.inertias)))
        setup = trial_setup(spec)
        law = learning_law(setup, spec.ilc.law)
        t0 = time.perf_counter()
        cond = plant_condition(law, setup)
        t_cond = time.perf_counter() - t0
        trials = max(2, int(round(fraction * args.trials)))
        try:
            sim = simulate(spec, setup=setup, iterations=trials, progress=False, law=law)
            rms, end = sim.rms_rad, "ran"
        except DivergenceError as err:
            rms, end = err.result.rms_rad, f"diverged at trial {err.trial}"  # type: ignore
        k = min(10, rms.size - 1)
        growth = (rms[-1] / rms[-1 - k]) ** (1.0 / k) if k > 0 else float("nan")
        rises = int(np.sum(np.diff(rms) > 0))
        print(f"\n{label}\n  {cond.summary()}\n  condition {t_cond:.3g} s; simulate: {end}, "
              f"{rms.size} trials, RMS {rms[0]:.3g} -> min {rms.min():.3g} (trial "
              f"{int(np.argmin(rms)) + 1}) -> last {rms[-1]:.3g} rad; trials with a rise: "
              f"{rises}; growth per trial over the last {k}: {growth:.4f}")
    print(f"\nload average {os.getloadavg()}")


if __name__ == "__main__":
    main()
