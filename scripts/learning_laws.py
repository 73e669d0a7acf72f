"""The learning laws on painting and painting_real, and the PD law's Q-filter under noise.

Writes the figures of docs/learning.md and prints its tables (markdown) and ``uptime``::

    python scripts/learning_laws.py --out docs/figures

1. Per problem, every law of ``[ilc].law`` on the same trials
   (:func:`rcopt.law_comparison.compare_laws`): one RMS-per-trial figure and one table, with
   the files' own keys (the norm-optimal law with the relaxation schedule painting.toml and
   painting_real.toml share); then the two goals of docs/learning.md: the trial at which each
   law reaches the PD law's last error on painting, and each law's floor against the PD
   law's on painting_real.
2. The norm-optimal law (full step) on painting_real for a few weights on the input change,
   and the RMS of what does not repeat.
3. The norm-optimal step fraction: constant fractions g and relaxation schedules
   (:class:`rcopt.learning.RelaxationSchedule`), each on painting_real (floor) and painting
   (the trial it reaches the PD law's last error at).
4. The gradient law with each of its options (``[ilc].step_rule``, ``preconditioner``,
   ``adjoint_around``) on painting and painting_real (``--only-gradient``: this study alone).
5. The PD law with a shift of ``--shift`` samples on painting_real (noise) over
   ``--long-trials`` trials: without a Q-filter, with the Q-filter
   :func:`rcopt.learning.q_design.design_q_filter` designs from the convergence condition
   alone, and with the one it caps where the spectrum of the measured error's non-repeating
   part (the difference of two trials without learning) exceeds that of the error to learn.

A thin shell: every number comes from the library.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
from pathlib import Path

import numpy as np

from rcopt.errors import DivergenceError
from rcopt.law_comparison import LAW_COLUMNS, compare_laws, law_table, plot_law_rms, trials_to
from rcopt.learning import RelaxationSchedule
from rcopt.learning.q_design import design_q_filter, error_spectrum
from rcopt.problem import LAWS, load_problem, problems_dir
from rcopt.simulation import simulate
from rcopt.trial import trial_setup


def _table(cols, rows) -> str:
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _floor(res) -> str:
    """The error floor as the laws table writes it: marked "(still falling)" where the run had
    not settled (:func:`rcopt.simulation.still_falling`)."""
    return f"{res.error_floor_rad:.3g}{_falling(res)}"


def _falling(res) -> str:
    return "" if res.floor_reached else " (still falling)"


def _with_ilc(spec, **changes):
    return dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc, **changes))


def _measured_error(sig):
    return sig.q_r - (sig.q if sig.q_m is None else sig.q_m)


def q_filter_study(shift: int, trials: int, out: Path) -> str:
    """PD with a shift of ``shift`` samples on painting_real: no Q-filter, the Q-filter of the
    convergence condition alone, and the one capped where the noise spectrum dominates."""
    base = load_problem(problems_dir() / "painting_real.toml")
    h = base.simulation.sample_time_s
    spec = _with_ilc(base, Delta_s=shift * h, divergence_factor=1e12)
    # two trials without learning: their difference is what does not repeat
    still = _with_ilc(spec, kp=(0.0,) * spec.n_joints, kd=(0.0,) * spec.n_joints)
    two = simulate(still, setup=trial_setup(still), iterations=2, progress=False)
    e1, e2 = _measured_error(two.first), _measured_error(two.last)
    noise = error_spectrum((e2 - e1) / np.sqrt(2.0), h)
    error = error_spectrum(e1, h)
    c = spec.controller

    def design(j, **spectra):
        return design_q_filter(c.Kp[j], c.Kd[j], spec.ilc.kp[j], spec.ilc.kd[j],
                               sample_time_s=h, Delta_s=shift * h, **spectra)

    mono = [design(j) for j in range(spec.n_joints)]
    capped = [design(j, noise_psd=noise, error_psd=error) for j in range(spec.n_joints)]
    f_mono = min(d.cutoff_hz for d in mono)
    f_cap = min(d.cutoff_hz for d in capped)
    runs = {}
    for label, fc in (("no Q-filter", None),
                      (f"Q from the convergence condition, {f_mono:.3g} Hz", f_mono),
                      (f"Q capped by the noise spectrum, {f_cap:.3g} Hz", f_cap)):
        s = _with_ilc(spec, q_filter_cutoff_hz=fc)
        try:
            runs[label] = simulate(s, setup=trial_setup(s), iterations=trials, progress=False)
        except DivergenceError as err:  # the guard is off (1e12); a blow-up still stops
            runs[label] = err.result  # type: ignore[attr-defined]
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 4.2), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2)
    for k, (label, r) in enumerate(runs.items()):
        ax.semilogy(np.arange(1, r.n_trials + 1), r.rms_rad, color=f"C{k}", lw=1, label=label)
    ax.set_xlabel("trial")
    ax.set_ylabel("RMS tracking error (rad)")
    ax.set_title(f"painting_real, PD law, Delta = {shift} samples")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    d, dc = mono[0], capped[0]
    f_hz = d.omega_rad_s[1:] / (2 * np.pi)
    bx.semilogx(f_hz, d.learning_factor[1:], color="C0", label="|L|: no filter")
    bx.semilogx(f_hz, (d.Q_magnitude * d.learning_factor)[1:], color="C1",
                label=f"|Q||L|, Q at {d.cutoff_hz:.3g} Hz")
    bx.semilogx(f_hz, (dc.Q_magnitude * dc.learning_factor)[1:], color="C2",
                label=f"|Q||L|, Q at {dc.cutoff_hz:.3g} Hz")
    bx.axhline(1.0, color="0.5", lw=0.8, ls=":")
    bx.set_xlabel("frequency (Hz)")
    bx.set_ylabel("learning factor per trial")
    bx.set_title(f"joint 1: sup |L| = {d.learning_factor.max():.4f}")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=8)
    fig.savefig(out / "learning_pd_qfilter.png", dpi=100)
    rows = []
    for label, r in runs.items():
        rms = np.where(np.isfinite(r.rms_rad), r.rms_rad, np.inf)
        k_min = int(np.argmin(rms))
        at = [f"{r.rms_rad[k - 1]:.3g}" if k <= r.n_trials else "-" for k in (80, 300, 500)]
        above = trials_to(-rms[k_min:], -10 * rms[k_min])  # first trial at 10 x the lowest
        rows.append((label, f"{rms[k_min]:.3g} (trial {k_min + 1})", *at,
                     "-" if above is None else str(above + k_min),
                     f"{r.rms_rad[-1]:.3g} (trial {r.n_trials})"))
    sups = ", ".join(f"joint {j + 1}: sup |L| = {m.learning_factor.max():.5f}, monotone "
                     f"cutoff {m.monotone_cutoff_hz:.4g} Hz (sup |Q||L| = {m.contraction:.4f}), "
                     f"noise cutoff {cp.noise_cutoff_hz} Hz"
                     for j, (m, cp) in enumerate(zip(mono, capped, strict=True)))
    return (_table(("run", "lowest RMS (rad)", "trial 80 (rad)", "trial 300 (rad)",
                    "trial 500 (rad)", "10 x the lowest at trial", "last (rad)"), rows)
            + f"\n\nQ design: {sups}.")


#: The [ilc] keys of a constant step fraction (no schedule).
CONSTANT = dict(relaxation_final=None, relaxation_trials=None, relaxation_schedule="step")


def _schedule_keys(schedule: RelaxationSchedule) -> dict:
    return dict(relaxation=schedule.initial, relaxation_final=schedule.final,
                relaxation_trials=schedule.trials, relaxation_schedule=schedule.kind)


def non_repeating_rms(spec) -> float:
    """What does not repeat: the RMS of the difference of two trials without learning,
    / sqrt 2, on the scale of ``rms_rad`` (the root of the sum over the joints of each joint's
    mean square)."""
    still = _with_ilc(spec, kp=(0.0,) * spec.n_joints, kd=(0.0,) * spec.n_joints)
    two = simulate(still, setup=trial_setup(still), iterations=2, progress=False)
    return float(np.sqrt(np.sum(np.mean(((two.first.q - two.last.q) / np.sqrt(2.0)) ** 2,
                                        axis=0))))


def weight_study(trials: int) -> str:
    """The norm-optimal law (full step) on painting_real for a few input-change weights."""
    spec = load_problem(problems_dir() / "painting_real.toml")
    setup = trial_setup(spec)
    rows = []
    for r in (1e-12, 1e-9, 1e-7, 1e-6):
        s = _with_ilc(spec, law="norm-optimal", weight_input_change=(r,) * spec.n_joints,
                      relaxation=1.0, **CONSTANT)
        res = simulate(s, setup=dataclasses.replace(setup, spec=s), iterations=trials,
                       progress=False)
        rows.append((f"{r:g}", *(f"{res.rms_rad[k - 1]:.3g}" if k <= res.n_trials else "-"
                                 for k in (2, 5, 10, 20)),
                     f"{res.rms_rad[-1]:.3g}", _floor(res)))
    sigma = non_repeating_rms(spec)
    return (_table(("weight_input_change", "trial 2", "trial 5", "trial 10", "trial 20",
                    f"trial {trials}", "floor"), rows)
            + f"\n\nNon-repeating error (RMS of the difference of two trials without "
            f"learning, / sqrt 2): {sigma:.3g} rad.")


def relaxation_study(trials: int, fractions=(1.0, 0.5, 0.3, 0.15, 0.1, 0.05),
                     schedules=None) -> str:
    """The norm-optimal law with a constant step fraction g, and with relaxation schedules:
    the floor on painting_real after ``trials`` trials (beside sigma sqrt(2 / (2 - g)) of its
    last fraction) and, on painting, the first trial at or below the PD law's
    trial-``trials`` error."""
    real = load_problem(problems_dir() / "painting_real.toml")
    ideal = load_problem(problems_dir() / "painting.toml")
    if schedules is None:
        shipped = RelaxationSchedule(initial=real.ilc.relaxation, final=real.ilc.relaxation_final,
                                     trials=real.ilc.relaxation_trials,
                                     kind=real.ilc.relaxation_schedule)
        schedules = (shipped,
                     RelaxationSchedule(initial=1.0, final=0.1, trials=3),
                     RelaxationSchedule(initial=1.0, final=0.05, trials=2),
                     RelaxationSchedule(initial=1.0, final=0.05, trials=4, kind="geometric"))
    pd = simulate(ideal, setup=trial_setup(ideal), iterations=trials, progress=False)
    target = float(pd.rms_rad[-1])
    sigma = non_repeating_rms(real)
    setups = {id(real): trial_setup(real), id(ideal): trial_setup(ideal)}
    cases = [(f"{g:g}", g, dict(relaxation=g, **CONSTANT)) for g in fractions]
    cases += [(f"schedule: {sc.describe()}", sc.final, _schedule_keys(sc)) for sc in schedules]
    rows = []
    for label, g_last, keys in cases:
        runs = []
        for base in (real, ideal):
            s = _with_ilc(base, law="norm-optimal", **keys)
            runs.append(simulate(s, setup=dataclasses.replace(setups[id(base)], spec=s),
                                 iterations=trials, progress=False))
        r_real, r_ideal = runs
        rows.append((label, *(f"{r_real.rms_rad[k - 1]:.3g}" if k <= r_real.n_trials else "-"
                              for k in (2, 5, 10, 20)),
                     f"{r_real.rms_rad[-1]:.3g}", _floor(r_real),
                     f"{sigma * np.sqrt(2.0 / (2.0 - g_last)):.3g}",
                     str(trials_to(r_ideal.rms_rad, target) or "-"),
                     f"{r_ideal.rms_rad[-1]:.3g}"))
    return (_table(("relaxation g", "trial 2", "trial 5", "trial 10", "trial 20",
                    f"trial {trials}", "floor (painting_real)", "sigma sqrt(2/(2-g))",
                    f"painting: trials to PD's trial-{trials} {target:.3g} rad",
                    f"painting: trial {trials}"), rows)
            + f"\n\nsigma (what does not repeat, painting_real) = {sigma:.3g} rad; g of the "
            "last column: the schedule's final fraction.")


#: The gradient law's options compared by :func:`gradient_study` ([ilc] keys).
GRADIENT_VARIANTS = (
    ("norm (default)", {}),
    ("line-search", dict(step_rule="line-search")),
    ("conjugate", dict(step_rule="conjugate")),
    ("line-search, model-inverse", dict(step_rule="line-search",
                                        preconditioner="model-inverse")),
    ("line-search, model-inverse, first-trial", dict(step_rule="line-search",
                                                     preconditioner="model-inverse",
                                                     adjoint_around="first-trial")),
    ("conjugate, model-inverse, first-trial", dict(step_rule="conjugate",
                                                   preconditioner="model-inverse",
                                                   adjoint_around="first-trial")),
    ("line-search, model-inverse, first-trial, phi = 0.3",
     dict(step_rule="line-search", preconditioner="model-inverse",
          adjoint_around="first-trial", step_fraction=0.3)),
    ("line-search, model-inverse, first-trial, phi = 0.15",
     dict(step_rule="line-search", preconditioner="model-inverse",
          adjoint_around="first-trial", step_fraction=0.15)),
)


def gradient_study(trials: int) -> str:
    """The gradient law with each of :data:`GRADIENT_VARIANTS` on painting and painting_real
    (the same trials per problem): the table of :func:`rcopt.law_comparison.law_table`, plus the
    first trial at or below the PD law's trial-``trials`` error and the update / trial ratio."""
    out = []
    for task in ("painting", "painting_real"):
        base = load_problem(problems_dir() / f"{task}.toml")
        setup = trial_setup(base)
        pd = compare_laws(base, ["pd"], setup=setup, iterations=trials).runs["pd"]
        target = float(pd.simulation.rms_rad[-1])
        rows = []
        for label, keys in GRADIENT_VARIANTS:
            spec = _with_ilc(base, law="gradient", **keys)
            cmp = compare_laws(spec, ["gradient"], setup=dataclasses.replace(setup, spec=spec),
                               iterations=trials)
            run = cmp.runs["gradient"]
            row = law_table(cmp)[0]
            rows.append((label, *row[1:], str(trials_to(run.simulation.rms_rad, target) or "-"),
                         f"{run.update_median_s / run.trial_mean_s:.2f}"))
            print(f"  {task}: {label}: done", flush=True)
        out.append(f"#### {task} (PD law's trial-{trials} error {target:.3g} rad)\n\n"
                   + _table(("gradient law", *LAW_COLUMNS[1:],
                             f"trials to PD's trial-{trials} error", "update / trial"), rows))
    return "\n\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/figures", help="folder for the figures")
    parser.add_argument("--trials", type=int, default=80, help="trials per law")
    parser.add_argument("--laws", default=",".join(LAWS), help="laws to compare")
    parser.add_argument("--shift", type=int, default=5, help="PD shift in samples (Q study)")
    parser.add_argument("--long-trials", type=int, default=1000,
                        help="trials of the Q-filter study")
    parser.add_argument("--only-gradient", action="store_true",
                        help="run only the gradient law's options (gradient_study)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    if args.only_gradient:
        print("\n### gradient law options\n\n" + gradient_study(args.trials), flush=True)
        print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
        return
    for task in ("painting", "painting_real"):
        spec = load_problem(problems_dir() / f"{task}.toml")
        cmp = compare_laws(spec, args.laws.split(","), iterations=args.trials,
                           progress=lambda line, t=task: print(f"  {t}: {line}", flush=True))
        (out / f"learning_laws_{task}.png").write_bytes(plot_law_rms(cmp))
        print(f"\n### {task}\n\n" + _table(LAW_COLUMNS, law_table(cmp)) + "\n", flush=True)
        if "pd" in cmp.runs:
            pd = cmp.runs["pd"].simulation
            target = float(pd.rms_rad[-1])
            for name, run in cmp.runs.items():
                floor = run.simulation.error_floor_rad
                print(f"{name}: first trial at or below the PD law's trial-{args.trials} error "
                      f"{target:.3g} rad: {trials_to(run.simulation.rms_rad, target)}; floor "
                      f"{floor:.4g} rad{_falling(run.simulation)}, "
                      f"{floor / pd.error_floor_rad:.4f} of the PD law's "
                      f"{pd.error_floor_rad:.4g} rad{_falling(pd)}")
    print("\n### norm-optimal weights on painting_real\n", flush=True)
    print(weight_study(args.trials), flush=True)
    print("\n### norm-optimal step fraction\n", flush=True)
    print(relaxation_study(args.trials), flush=True)
    print("\n### gradient law options\n\n" + gradient_study(args.trials), flush=True)
    print("\n### PD law under noise, Q-filter\n", flush=True)
    print(q_filter_study(args.shift, args.long_trials, out))
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
