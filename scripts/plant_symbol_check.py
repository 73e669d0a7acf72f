"""The model-based laws' proven plant condition against the simulator (docs/learning.md).

For painting variants (law, step, plant scale) it prints the proven long-horizon bound
(:func:`rcopt.learning.plant_symbol.plant_symbol_condition`) over the trial's configurations
(:func:`rcopt.law_comparison.trial_cover`, the default) and over every configuration, and the
RMS error of a run of the simulator with that law: a certified case should converge over many
trials, a refused one should show growth. It also prints the largest theta2 tracking error of
the first and the last trial and whether both stay in the trial's cover.

    python scripts/plant_symbol_check.py [--trials 200]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from rcopt.errors import DivergenceError
from rcopt.law_comparison import plant_condition, trial_cover
from rcopt.problem import load_problem, problems_dir
from rcopt.simulation import learning_law, simulate
from rcopt.trial import trial_setup

#: (label, [ilc] changes, plant mass-and-inertia scale (one for both links, or one per link)
#: or None for the file's plant, share of --trials)
CASES = (
    ("gradient phi = 1, the file's plant", {"law": "gradient"}, None, 1.0),
    ("gradient phi = 1, plant 0.6 x the model", {"law": "gradient"}, 0.6, 1.0),
    ("gradient phi = 1.5, plant 0.6 x the model", {"law": "gradient", "step_fraction": 1.5},
     0.6, 1.0),
    ("gradient phi = 1.9, the file's plant", {"law": "gradient", "step_fraction": 1.9}, None,
     0.25),
    ("gradient phi = 1.5, plant 8 x the model", {"law": "gradient", "step_fraction": 1.5},
     8.0, 0.25),
    ("gradient phi = 1, plant 20 x the model", {"law": "gradient"}, 20.0, 0.25),
    ("norm-optimal (the file's schedule), the file's plant", {"law": "norm-optimal"}, None,
     1.0),
    ("norm-optimal (the file's schedule), plant 1.3 x the model", {"law": "norm-optimal"},
     1.3, 1.0),
    ("norm-optimal, g = 1 throughout, plant 0.55 x the model",
     {"law": "norm-optimal", "relaxation_final": 1.0}, 0.55, 1.0),
    ("norm-optimal, g = 1 throughout, plant 0.4 x the model",
     {"law": "norm-optimal", "relaxation_final": 1.0}, 0.4, 0.2),
    ("norm-optimal, g = 1 throughout, plant's first link 0.3 x the model's",
     {"law": "norm-optimal", "relaxation_final": 1.0}, (0.3, 1.0), 1.0),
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
            f = scale if isinstance(scale, tuple) else (scale,) * len(r.masses)
            spec = dataclasses.replace(spec, plant=dataclasses.replace(
                spec.plant, masses=tuple(a * m for a, m in zip(f, r.masses, strict=True)),
                inertias=tuple(a * i for a, i in zip(f, r.inertias, strict=True))))
        setup = trial_setup(spec)
        law = learning_law(setup, spec.ilc.law)
        t0 = time.perf_counter()
        cond = plant_condition(law, setup)
        t_cond = time.perf_counter() - t0
        every = plant_condition(law, setup, configurations="every")
        trials = max(2, int(round(fraction * args.trials)))
        try:
            sim = simulate(spec, setup=setup, iterations=trials, progress=False, law=law)
            rms, end = sim.rms_rad, "ran"
            cover = trial_cover(setup)
            e2 = max(float(np.max(np.abs(np.asarray(tr.q_r)[:, 1] - np.asarray(tr.q)[:, 1])))
                     for tr in (sim.first, sim.last))
            inside = all(bool(np.all(cover.contains(np.asarray(tr.q))))
                         for tr in (sim.first, sim.last))
            stay = (f"largest theta2 error of the first and last trial {e2:.3g} rad, "
                    f"{'both in' if inside else 'NOT both in'} the trial's cover")
        except DivergenceError as err:
            rms, end = err.result.rms_rad, f"diverged at trial {err.trial}"  # type: ignore
            stay = "diverged"
        k = min(10, rms.size - 1)
        growth = (rms[-1] / rms[-1 - k]) ** (1.0 / k) if k > 0 else float("nan")
        rises = int(np.sum(np.diff(rms) > 0))
        print(f"\n{label}\n  {cond.summary()}\n  over every configuration: "
              f"{'holds' if every.holds else 'FAILS'}, sup sigma <= {every.value:.4g}\n"
              f"  condition {t_cond:.3g} s; simulate: {end}, "
              f"{rms.size} trials, RMS {rms[0]:.3g} -> min {rms.min():.3g} (trial "
              f"{int(np.argmin(rms)) + 1}) -> last {rms[-1]:.3g} rad; trials with a rise: "
              f"{rises}; growth per trial over the last {k}: {growth:.4f}; {stay}")
    print(f"\nload average {os.getloadavg()}")


if __name__ == "__main__":
    main()
