r"""Learning laws side by side on one problem: ``rcopt design --laws pd,norm-optimal``.

Each law of ``[ilc].law``'s choices (:data:`rcopt.problem.LAWS`) runs the same trials of the
same trial setup (:func:`rcopt.simulation.simulate` with the law of
:func:`rcopt.simulation.learning_law`): the same plant, reference and non-repeating draws. Per
law the comparison keeps its :class:`~rcopt.simulation.SimulationResult` and the numbers of
docs/learning.md's table:

- the trials to reach an RMS error of :data:`LEVELS_RAD` (1e-5 and 1e-6 rad), the first trial
  :math:`i` with :math:`e_i \le` the level (None: not reached in the run);
- the error after the last trial and the error floor (:func:`rcopt.simulation.error_floor`);
- the median wall time of one update between trials, the mean wall time of one plant trial
  (the compiled rollout and its metrics) and the law's build time.

:func:`plot_law_rms` draws one figure (every law's RMS error per trial, log scale) and
:func:`law_table` gives one table; the design report shows both (:mod:`rcopt.report`).

Examples
--------
>>> trials_to([1e-3, 2e-5, 8e-6, 9e-7], 1e-5), trials_to([1e-3, 2e-5], 1e-6)
(3, None)
"""

from __future__ import annotations

import dataclasses
import io
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rcopt._validation import check_choice, check_scalar
from rcopt.certificate import StabilityReport, with_learning_law
from rcopt.errors import DivergenceError, InputError
from rcopt.learning import GradientILC, NormOptimalILC, TrialMap, TrialPoint, operator_norm
from rcopt.learning.analysis import (
    JacobianOperator,
    LawConvergence,
    gradient_convergence,
    norm_optimal_convergence,
    norm_optimal_plant_convergence,
)
from rcopt.learning.plant_symbol import (
    ConfigurationCover,
    every_configuration,
    largest_proven_step,
    plant_symbol_condition,
)
from rcopt.problem import LAWS, ProblemSpec
from rcopt.simulation import (
    SimulationResult,
    cover_exit,
    learning_law,
    plant_rollout,
    simulate,
    trial_cover,
)
from rcopt.trial import TrialSetup, trial_setup

__all__ = [
    "LEVELS_RAD",
    "MODEL_CHECK_ITERATIONS",
    "LawRun",
    "LawComparison",
    "parse_laws",
    "trials_to",
    "compare_laws",
    "law_table",
    "plot_law_rms",
    "LawConditions",
    "LATER_TRIALS_NOT_CHECKED",
    "law_conditions",
    "check_finite_trial",
    "finite_trial_text",
    "plant_condition",
    "trial_cover",
]

#: How :func:`law_conditions`'s line on the trials after the first begins (``rcopt design``
#: checks them on the simulated trials and moves the line to what is checked).
LATER_TRIALS_NOT_CHECKED = "that the trials after the first stay in the plant condition's cover"

#: RMS error levels (rad) whose first trial the comparison reports.
LEVELS_RAD = (1e-5, 1e-6)

#: Least power iterations of the gradient law's step bound in :func:`law_conditions` (the law's
#: own ``norm_iterations`` when larger). The upper bound holds except with probability 1e-3 by
#: the Kuczynski-Wozniakowski factor, which at painting's size (12 002) is 1.49 after 30
#: iterations and 1.12 after 100 (:func:`rcopt.learning.power_method_upper_factor`): with 30 a
#: step fraction above 2 / 1.49 = 1.34 could not pass, with 100 up to 1.78 can.
MODEL_CHECK_ITERATIONS = 100


def parse_laws(text: str) -> tuple[str, ...]:
    """``"pd,norm-optimal"`` -> ``("pd", "norm-optimal")``, each checked against
    :data:`rcopt.problem.LAWS`.

    Examples
    --------
    >>> parse_laws("pd, norm-optimal")
    ('pd', 'norm-optimal')
    """
    names = tuple(w.strip() for w in str(text).split(",") if w.strip())
    bad = [w for w in names if w not in LAWS]
    if not names or bad or len(set(names)) != len(names):
        raise InputError(
            f"--laws = {text!r}; expected a comma-separated list of distinct laws from "
            + ", ".join(LAWS) + "."
        )
    return names


def trials_to(rms: Any, level: float) -> int | None:
    """The first trial (1-based) whose RMS error is at most ``level``, or None."""
    e = np.asarray(rms, dtype=float).ravel()
    hit = np.flatnonzero(e <= float(level))
    return int(hit[0]) + 1 if hit.size else None


@dataclass(frozen=True, kw_only=True)
class LawRun:
    """One law's trials in a :class:`LawComparison`."""

    law: str
    """The law's name (one of :data:`rcopt.problem.LAWS`)."""
    simulation: SimulationResult
    """Its trials (up to the diverging one when it diverged)."""
    diverged_at: int | None
    """The trial the divergence guard stopped at, or None."""
    build_s: float
    """Time to build the law (trial map and solver; 0 for the PD law), s."""

    @property
    def trials_to_levels(self) -> tuple[int | None, ...]:
        """:func:`trials_to` of each of :data:`LEVELS_RAD`."""
        return tuple(trials_to(self.simulation.rms_rad, lv) for lv in LEVELS_RAD)

    @property
    def trial_mean_s(self) -> float:
        """Mean wall time of one plant trial (rollout and metrics, the updates taken out), s."""
        sim = self.simulation
        return float((sim.wall_s - float(np.sum(sim.update_s))) / sim.n_trials)

    @property
    def update_median_s(self) -> float:
        """Median wall time of one update between trials, s (NaN with a single trial)."""
        u = np.asarray(self.simulation.update_s)
        return float(np.median(u)) if u.size else float("nan")


@dataclass(frozen=True, kw_only=True)
class LawComparison:
    """The laws of one problem on one trial setup (:func:`compare_laws`)."""

    task: str
    """Task name."""
    iterations: int
    """Trials per law."""
    method: str | None
    """The reference (spline method) the trials follow, when a design chose it."""
    runs: Mapping[str, LawRun]
    """Per law, in the order asked."""
    wall_s: float
    """Wall time of the whole comparison, s."""

    def metrics(self) -> dict[str, Any]:
        """A JSON-serialisable dict of the table's numbers and each law's RMS per trial."""
        out: dict[str, Any] = {}
        for name, run in self.runs.items():
            sim = run.simulation
            out[name] = {
                "learning": sim.learning,
                "rms_rad": sim.rms_rad.tolist(),
                "trials_to_rad": {f"{lv:g}": t for lv, t in zip(LEVELS_RAD,
                                                                  run.trials_to_levels,
                                                                  strict=True)},
                "rms_last_rad": float(sim.rms_rad[-1]),
                "error_floor_rad": sim.error_floor_rad,
                "update_median_s": run.update_median_s,
                "trial_mean_s": run.trial_mean_s,
                "build_s": run.build_s,
                "diverged_at": run.diverged_at,
                "trial_cover": (None if sim.cover_check is None
                                else sim.cover_check.as_dict()),
                **({"steps_clamped": list(sim.steps_clamped)} if sim.step_sizes.size else {}),
            }
        return {"task": self.task, "iterations": self.iterations, "method": self.method,
                "laws": out, "wall_s": self.wall_s}


def compare_laws(
    spec: ProblemSpec,
    laws: Sequence[str],
    *,
    setup: TrialSetup | None = None,
    iterations: int | None = None,
    method: str | None = None,
    backend: str = "auto",
    reuse: Mapping[str, SimulationResult] | None = None,
    progress: Callable[[str], None] | None = None,
) -> LawComparison:
    """Run each law of ``laws`` on the same trials of ``spec``.

    Parameters
    ----------
    spec : ProblemSpec
    laws : sequence of str
        Names from :data:`rcopt.problem.LAWS`, each once.
    setup : rcopt.trial.TrialSetup, optional
        The trial setup (default :func:`rcopt.trial.trial_setup` of ``spec``).
    iterations : int, optional
        Trials per law, default ``[ilc].iterations``.
    method : str, optional
        The name of the reference the setup follows, for the report.
    backend : {"auto", "compiled", "vm"}
        Of the rollouts and the model-based laws.
    reuse : mapping of str to SimulationResult, optional
        Runs already made on this setup with this many trials (the design's own trials of
        ``[ilc].law``), taken instead of running them again.
    progress : callable, optional
        Called with one line per law when it is done.

    Returns
    -------
    LawComparison
    """
    t_start = time.perf_counter()
    names = parse_laws(",".join(laws))
    setup = trial_setup(spec) if setup is None else setup
    n = spec.ilc.iterations if iterations is None else int(
        check_scalar("iterations", iterations, integer=True, positive=True))
    runs: dict[str, LawRun] = {}
    for name in names:
        done = (reuse or {}).get(name)
        if done is not None and done.n_trials == n:
            runs[name] = LawRun(law=name, simulation=done, diverged_at=None,
                                build_s=done.law_build_s)
        else:
            t0 = time.perf_counter()
            law = learning_law(setup, name, backend=backend)
            build = 0.0 if name == "pd" else time.perf_counter() - t0
            diverged = None
            try:
                sim = simulate(spec, setup=setup, iterations=n, progress=False, backend=backend,
                               law=law)
            except DivergenceError as err:
                sim, diverged = err.result, err.trial  # type: ignore[attr-defined]
            runs[name] = LawRun(law=name, simulation=sim, diverged_at=diverged, build_s=build)
        if progress is not None:
            r = runs[name]
            progress(f"{name}: RMS {r.simulation.rms_rad[0]:.3g} -> "
                     f"{r.simulation.rms_rad[-1]:.3g} rad over {r.simulation.n_trials} trials, "
                     f"update {r.update_median_s * 1e3:.3g} ms")
    return LawComparison(task=spec.task.name, iterations=n, method=method, runs=runs,
                         wall_s=time.perf_counter() - t_start)


#: The columns of :func:`law_table`.
LAW_COLUMNS = ("law", "trials to 1e-5 rad", "trials to 1e-6 rad", "RMS after last trial (rad)",
               "error floor (rad)", "update (ms)", "trial (ms)", "build (s)")


def law_table(comparison: LawComparison) -> tuple[tuple[str, ...], ...]:
    """One row per law, in :data:`LAW_COLUMNS` order ("-": level not reached)."""
    rows = []
    for name, run in comparison.runs.items():
        sim = run.simulation
        reach = tuple("-" if t is None else str(t) for t in run.trials_to_levels)
        last = f"{sim.rms_rad[-1]:.3g}" + (f" (diverged at {run.diverged_at})"
                                           if run.diverged_at else f" (trial {sim.n_trials})")
        floor = f"{sim.error_floor_rad:.3g}" + ("" if sim.floor_reached else " (still falling)")
        rows.append((name, *reach, last, floor,
                     f"{run.update_median_s * 1e3:.3g}", f"{run.trial_mean_s * 1e3:.3g}",
                     f"{run.build_s:.3g}"))
    return tuple(rows)


def plot_law_rms(comparison: LawComparison, *, title: str | None = None) -> bytes:
    """Every law's RMS error per trial on one log-scale axis, as PNG bytes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for k, (name, run) in enumerate(comparison.runs.items()):
        rms = run.simulation.rms_rad
        ax.semilogy(np.arange(1, rms.size + 1), rms, marker=".", color=f"C{k}",
                    label=f"{name} (floor {run.simulation.error_floor_rad:.2g} rad)")
    for lv in LEVELS_RAD:
        ax.axhline(lv, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("trial")
    ax.set_ylabel("RMS tracking error (rad)")
    ax.set_title(title or f"{comparison.task}: learning laws")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


@dataclass(frozen=True, kw_only=True)
class LawConditions:
    """What ``rcopt verify`` checks of a model-based law's convergence (:func:`law_conditions`).

    The certificate's ILC part (:func:`rcopt.certificate.certify_problem`) is the PD law's
    analysis; for ``[ilc].law`` = ``"gradient"`` or ``"norm-optimal"`` these lines say what
    is checked of the law that runs, and what is not.
    """

    law: str
    """The law checked."""
    holds: bool
    """Whether every checked condition holds."""
    checked: tuple[str, ...]
    """One line per condition checked, with its numbers."""
    not_checked: tuple[str, ...]
    """One line per condition the law needs that is not checked."""
    jacobian_norm: float | None
    """The power-method estimate of ||G||_2 on the nominal model's trial (u_l = 0, no
    disturbance), a lower bound, per N m; None for the PD law."""
    conditions: tuple[LawConvergence, ...] = ()
    """The law's own analyses (:mod:`rcopt.learning.analysis`), the model's conditions first,
    then the plant's condition (:func:`plant_condition`)."""
    cover: ConfigurationCover | None = None
    """The trial's cover (:func:`trial_cover`) the plant's condition is proven over; None
    when it is proven over every configuration, or not proven (estimated, not analysed).
    Whether the simulated trials stay in it is checked by :func:`rcopt.simulation.simulate`
    (:class:`rcopt.simulation.CoverCheck`)."""
    finite_trial: LawConvergence | None = None
    """With ``finite_trial=True`` (``rcopt verify --finite-trial``): the plant's condition at
    the trial's own size N, :func:`plant_condition` with ``method="lanczos"``, beside the
    long-horizon symbol that :attr:`conditions` proves: status "estimated" (a Lanczos lower
    bound of the finite trial's norm: it can show a violation, never prove the condition),
    not one of :attr:`conditions` (it does not decide); None otherwise."""
    finite_trial_s: float | None = None
    """Wall time of :attr:`finite_trial`, s."""
    n_samples: int | None = None
    """N + 1, the samples of the trial :attr:`finite_trial` is of."""
    finite_trial_note: str = ""
    """With ``finite_trial=True`` where there is nothing to estimate beside the plant
    condition (it is the estimate already, or not analysed): why; else ``""``."""

    def finite_trial_line(self) -> str | None:
        """The finite trial's estimate in one line, labelled as such (None without it)."""
        f = self.finite_trial
        if f is None:
            return self.finite_trial_note or None
        return finite_trial_text(f.as_dict(), self.n_samples, self.finite_trial_s)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: name, holds, each condition (value, limit, margin, status, scope,
        holds, reason; non-finite numbers as None), what is checked and what is not, the
        cover the plant's condition is proven over (None: every configuration, or none), and
        with ``finite_trial`` the estimate at the trial's size (``n_samples``, ``wall_s``,
        ``text``)."""
        cov, f = self.cover, self.finite_trial
        return {"name": self.law, "holds": self.holds,
                "finite_trial": None if self.finite_trial_line() is None else {
                    **({} if f is None else f.as_dict()), "n_samples": self.n_samples,
                    "wall_s": self.finite_trial_s, "text": self.finite_trial_line()},
                "conditions": [c.as_dict() for c in self.conditions],
                "checked": list(self.checked), "not_checked": list(self.not_checked),
                "jacobian_norm": self.jacobian_norm,
                "cover": None if cov is None else {
                    "theta2_min_rad": cov.theta2_min_rad, "theta2_max_rad": cov.theta2_max_rad,
                    "cos_range": list(cov.cos_range), "margin_rad": cov.margin_rad,
                    "label": cov.label}}

    def lines(self) -> list[str]:
        """The lines ``rcopt verify`` prints."""
        head = (f"learning law {self.law}: "
                + ("the checked conditions hold" if self.holds else "a checked condition FAILS"))
        scope = ("  (the certificate's ILC analysis above is the PD law's, of [ilc] kp, kd, "
                 f"Delta_s; the law that runs is {self.law}, checked here)")
        fin = self.finite_trial_line()
        return ([head, scope] + [f"  checked: {c}" for c in self.checked]
                + ([] if fin is None else [f"  {fin}"])
                + [f"  not checked: {c}" for c in self.not_checked])


def finite_trial_text(cond: Mapping[str, Any], n_samples: int | None,
                      wall_s: float | None) -> str:
    """``rcopt verify --finite-trial``'s line: the Lanczos estimate of the plant's condition
    at the trial's size (``cond``: :meth:`LawConvergence.as_dict` of :func:`plant_condition`
    with ``method="lanczos"``), labelled as an estimate beside the long-horizon symbol."""
    value = cond.get("value")
    size = "" if n_samples is None else f" (N + 1 = {n_samples} samples)"
    took = "" if wall_s is None else f"; {wall_s:.3g} s"
    if cond.get("status") != "estimated" or value is None:
        return (f"finite trial{size}: {cond.get('condition')}: {cond.get('status')}: "
                f"{cond.get('reason')}{took}")
    verdict = ("not refuted" if cond.get("holds") else "REFUTED (the lower bound is above the "
               "limit: the finite trial's error map expands)")
    return (f"finite trial{size}, beside the long-horizon symbol: {cond['condition']}: "
            f"ESTIMATED lower bound {value:.9g} of the norm at the trial's size (limit "
            f"{cond.get('limit'):g}): {verdict}; a Lanczos estimate can refute the condition, "
            f"never prove it (scope {cond.get('scope')}{took})")


def law_conditions(
    spec: ProblemSpec, *, setup: TrialSetup | None = None, backend: str = "auto",
    finite_trial: bool = False,
) -> LawConditions:
    r"""Check the convergence condition of ``[ilc].law`` that can be checked today.

    - ``"pd"``: nothing here; the certificate's ILC analysis is this law's.
    - ``"gradient"``: the step :math:`\beta = \phi/\hat\sigma^2` with
      :math:`\hat\sigma` the power-method estimate of :math:`\lVert G\rVert_2` on the
      nominal model's trial, and the bound :math:`\beta\lVert G\rVert^2 < 2` (monotone on the
      model): it holds as long as :math:`\lVert G\rVert < \hat\sigma\sqrt{2/\phi}`; the
      estimate is a lower bound whose last relative change is reported, and the law's own
      analysis (:func:`rcopt.learning.analysis.gradient_convergence`) makes it an upper bound
      with failure probability 1e-3 from at least :data:`MODEL_CHECK_ITERATIONS` power
      iterations.
    - ``"norm-optimal"``: the Amann-Owens property (the error norm does not increase on the
      model) needs R + S > 0 (checked at load) and S = 0; the contraction along the top
      singular direction, :math:`r/(r + q\hat\sigma^2)`, is reported.

    For either, the condition on the plant of the file (:func:`plant_condition`): proven for
    the long-horizon operator of the frozen loop at every configuration of the trial's cover
    (:func:`trial_cover`; :mod:`rcopt.learning.plant_symbol`, status "proven (long-horizon
    symbol)": shown, with
    its margin, but it does not certify the finite trial), or, where that analysis does not
    cover the loop, the Lanczos estimate at the trial's size (a lower bound of the norm, so
    shown but never certifying). Not checked: the linearisation around later trials.

    With ``finite_trial`` (``rcopt verify --finite-trial``) and a plant condition proven by
    the symbol, also the Lanczos estimate at the trial's own size N beside it
    (:attr:`LawConditions.finite_trial`: shown, labelled as an estimate, not deciding; about
    4 s on painting, so not by default).
    """
    name = spec.ilc.law
    if name == "pd":
        return LawConditions(law=name, holds=True, checked=(), not_checked=(),
                             jacobian_norm=None)
    setup = trial_setup(spec) if setup is None else setup
    law = learning_law(setup, name, backend=backend)
    shape = (setup.n_steps + 1, setup.n_joints)
    step, est0 = None, None
    if isinstance(law, GradientILC):  # the law's step, also for the plant condition
        est0 = law.jacobian_norm(law.point(None), np.zeros(shape))
        if law.step_rule == "norm":
            step = law.step_fraction / est0.norm**2
    plant_cond = plant_condition(law, setup, backend=backend, step_size=step)
    finite: dict[str, Any] = {}
    if finite_trial and plant_cond.status == "proven (long-horizon symbol)":
        t_fin = time.perf_counter()
        fin = plant_condition(law, setup, backend=backend, method="lanczos")
        finite = {"finite_trial": fin, "finite_trial_s": time.perf_counter() - t_fin,
                  "n_samples": setup.n_steps + 1}
    elif finite_trial:  # nothing to put beside it: say why
        finite = {"n_samples": setup.n_steps + 1, "finite_trial_note": (
            "finite trial: the plant condition above is already the Lanczos estimate at the "
            "trial's size (the long-horizon symbol does not analyse this loop)"
            if plant_cond.status == "estimated" else
            f"finite trial: not analysed, as the plant condition above ({plant_cond.reason})")}
    if plant_cond.status == "proven (long-horizon symbol)":
        cover = plant_cond.details.configurations
        first = ("the finite horizon of the trial on the plant: the plant condition is proven "
                 "for the long-horizon (bi-infinite) operator of the frozen loop, at every "
                 "configuration of its cover (in the plant condition's line), not for the "
                 "N-sample "
                 "trial nor along the moving arm (rcopt.learning.plant_symbol)")
    else:
        first = ("a proven bound of the condition on the plant (the update's map with the "
                 "plant's trial map G_p in place of the model's G): it is estimated (a Lanczos "
                 "lower bound of the norm), so the plant is not certified on it")
    not_checked = (
        first,
        "the linearisation around later trials (checked at u_l = 0 without disturbance)",
    )
    proven_over = None
    if plant_cond.status == "proven (long-horizon symbol)" and cover.margin_rad > 0:
        proven_over = cover
        not_checked += (f"{LATER_TRIALS_NOT_CHECKED} "
                        f"(theta2 error below {cover.margin_rad:g} rad): rcopt simulate and "
                        "rcopt design check every simulated trial and say which trials the "
                        "proof covers",)
    if isinstance(law, GradientILC):
        pt = law.point(None)
        est = est0
        phi = law.step_fraction
        # the law's own analysis (rcopt.learning.analysis): an upper bound of beta ||G||^2
        # with a stated failure probability for the fixed step, phi < 2 for a line search
        conv = gradient_convergence(
            phi / est.norm**2, JacobianOperator.from_trial_map(law.trial_map, pt, np.zeros(shape)),
            step_rule=law.step_rule, step_fraction=phi,
            iterations=max(law.norm_iterations, MODEL_CHECK_ITERATIONS),
            preconditioned=law.preconditioner is not None, adjoint_around=law.adjoint_around)
        holds = bool(est.norm > 0 and 0 < phi < 2 and conv.holds)
        fixed = law.step_rule == "norm"
        conds = (conv, plant_cond)
        checked = (conv.summary(), plant_cond.summary()) + ((
            f"step beta = {phi:g} / ||G||^2 = {phi / est.norm**2:.4g} (N m)^2/rad^2 with "
            f"||G||_2 >= {est.norm:.4g} rad/(N m) (power method, {est.iterations} iterations, "
            f"last relative change {est.relative_change:.2g}); beta ||G||^2 < 2 holds while "
            f"||G||_2 < {est.norm * np.sqrt(2 / phi):.4g} (a factor {np.sqrt(2 / phi):.3g} "
            "above the estimate)",) if fixed else ())
        return LawConditions(law=name, holds=holds, checked=checked, not_checked=not_checked,
                             jacobian_norm=est.norm, conditions=conds, cover=proven_over,
                             **finite)
    assert isinstance(law, NormOptimalILC)
    tm = law.solver.trial_map
    pt = TrialPoint(x0=law.x0, d=np.zeros(shape), stages=law.stages, params=law.params)
    u0 = np.zeros(shape)
    est = operator_norm(lambda v: tm.jvp(pt, u0, v), lambda w: tm.vjp(pt, u0, w), shape,
                        iterations=30)
    q, r, s = (np.asarray(w, dtype=float) for w in (law.q_e, law.r, law.s))
    holds = bool(np.all(r + s > 0) and np.all(s == 0))
    analysis: tuple[str, ...] = ()
    conds: tuple[LawConvergence, ...] = ()
    if np.all(r > 0):  # the law's own analysis (rcopt.learning.analysis), on the model
        conv = norm_optimal_convergence(q, r, JacobianOperator.from_trial_map(tm, pt, u0), s=s,
                                        relaxation=law.relaxation)
        analysis = (conv.summary(),)
        conds = (conv,)
        holds = holds and (conv.holds or conv.status == "not analysed")
    gs = law.schedule.fractions
    full = r / (r + q * est.norm**2)
    factor = np.concatenate([full if g == 1 else 1.0 - g * (1.0 - full) for g in gs])
    rate = ("r/(r + q ||G||^2)" if gs == (1.0,)
            else "1 - g q ||G||^2/(r + q ||G||^2) (step fraction"
            + (f" g = {gs[0]:g})" if len(gs) == 1
               else "s g = " + ", ".join(f"{g:g}" for g in gs) + ", per g and joint)"))
    checked = (
        *analysis,
        f"R + S > 0 per joint (the step is unique): R = {r.tolist()}, S = {s.tolist()}",
        "S = 0: the error norm does not increase on the model (Amann-Owens)" if np.all(s == 0)
        else "S > 0: converges to a balance of error and input, not monotone in e alone",
        f"||G||_2 >= {est.norm:.4g} rad/(N m) (power method): the error along the top "
        f"singular direction shrinks by {rate} = "
        + ", ".join(f"{f:.3g}" for f in factor) + " per trial; directions with small "
        "singular values (high frequencies) shrink slowly",
    )
    return LawConditions(law=name, holds=holds, checked=(*checked, plant_cond.summary()),
                         not_checked=not_checked, jacobian_norm=est.norm,
                         conditions=(*conds, plant_cond), cover=proven_over, **finite)


def _first_trial_in(cover: ConfigurationCover, setup: TrialSetup,
                    model: tuple[TrialMap, TrialPoint] | None = None) -> ConfigurationCover:
    """``cover`` if the plant's first trial (u_l = 0, the nominal draws) stays in it, and the
    model's trial at ``model`` (the trial map and point the law linearises around, u_l = 0)
    too, with that said in its label; else every configuration, with the reason.

    Checked at every sample with the radius the arm moves between samples, half a sample
    time at the trial's largest theta2 rate. The plant's rollout runs on CasADi's virtual
    machine (about a second at N = 6 000, nothing to compile; the same states as the
    compiled rollout to rounding); the model's on the law's own trial map."""
    if cover.cos_range == (-1.0, 1.0):
        return cover
    n = setup.n_joints
    shape = (setup.n_steps + 1, n)
    u0 = np.zeros(shape)
    tm_p = TrialMap(plant_rollout(setup), backend="vm")
    pt_p = TrialPoint(x0=setup.x0, d=np.zeros(shape), stages=setup.stages, params=setup.params)
    runs = [("the plant's first trial (u_l = 0)", tm_p.states(pt_p, u0))]
    if model is not None:
        runs.append(("the model's trial the law linearises around (u_l = 0)",
                     model[0].states(model[1], u0)))
    said = []
    for what, x in runs:
        q = x[:, :n]
        e2 = float(np.max(np.abs(setup.q_r[:, 1] - q[:, 1])))
        k = cover_exit(cover, q, x[:, n : 2 * n], setup.sample_time_s)
        if k is not None:
            return dataclasses.replace(every_configuration(), label=(
                f"every configuration: {what} leaves the trial's cover ({cover.describe()}) at "
                f"t = {setup.t[k]:.3g} s (largest theta2 error {e2:.3g} rad)"))
        said.append(f"{what} (largest theta2 error {e2:.3g} rad)")
    return dataclasses.replace(cover, label=(
        f"{cover.label}; " + " and ".join(said) + " stay in it (every sample, with the motion "
        "between samples); the simulated trials are checked by rcopt simulate and rcopt "
        "design (rcopt.simulation.CoverCheck), not here"))


def plant_condition(law: Any, setup: TrialSetup, *, backend: str = "auto",
                    lanczos_steps: int = 40, method: str = "symbol",
                    step_size: float | None = None,
                    configurations: str = "trial") -> LawConvergence:
    r"""The model-based law's condition on the plant of the file.

    ``method = "symbol"`` (default): the proven long-horizon condition of the frozen loop,
    :func:`rcopt.learning.plant_symbol.plant_symbol_condition` (status "proven (long-horizon
    symbol)"; the gradient law's beta is ``step_size`` or ``phi / ||G||^2`` from the power
    method on the model's nominal trial); where that analysis does not cover the loop (observer
    B, unequal gains or weights, more joints) it falls back to the estimate below.

    The gradient law's line search (``step_rule = "line-search"``, either method): with
    :attr:`~rcopt.learning.GradientILC.max_step` the symbol's condition for every step in
    (0, max_step] (``step_range``; the preconditioned direction as the norm-optimal update
    with the step as its fraction), without it "not analysed" with the bound that would be
    proven in the reason; the conjugate rule: "not analysed" (its direction carries the
    earlier trials' errors).

    ``method = "lanczos"``: the condition at the trial's size, estimated:

    Both maps are linearised around the plant's first trial (u_l = 0, the nominal draws: no
    noise, the file's disturbance), where the law takes its first step: :math:`G_p` of the
    plant's trial map (:func:`rcopt.simulation.plant_rollout`), and G of the model's, driven by
    the observer's estimate :math:`\hat\tau_d` of that plant trial as the law is
    (:func:`rcopt.learning.operating_disturbance`). Norm-optimal:
    :func:`rcopt.learning.analysis.norm_optimal_plant_convergence` with H^-1 by the Riccati
    sweep of the law's own linearisation; gradient (fixed step): :math:`\lVert I - \beta G_pG^T
    \rVert_2 \le 1` with the law's :math:`\beta = \phi/\hat\sigma^2`
    (:func:`rcopt.learning.analysis.gradient_convergence`). Both are Lanczos estimates
    (lower bounds): status "estimated", scope "plant of the file"; the wall time is in the
    reason.

    Parameters
    ----------
    law : GradientILC or NormOptimalILC
        The law of :func:`rcopt.simulation.learning_law` for ``setup``.
    setup : rcopt.trial.TrialSetup
    backend : {"auto", "compiled", "vm"}
        Of the plant's trial map.
    lanczos_steps : int
        Most Lanczos steps (two products with the error map each, and one Riccati sweep
        each way for the norm-optimal law's H^-1).
    method : {"symbol", "lanczos"}
        The proven long-horizon symbol, or the Lanczos estimate at the trial's size.
    step_size : float, optional
        The gradient law's beta for ``"symbol"`` (default: from the power method).
    configurations : {"trial", "every"}
        The frozen configurations ``"symbol"`` proves: the trial's (:func:`trial_cover`: the
        reference's theta2 range :data:`~rcopt.learning.plant_symbol.COVER_MARGIN_RAD`
        wider on each side, which holds every configuration of a trial whose theta2 tracking
        error stays below that margin; the plant's first trial and the model's trial the law
        linearises around are run, u_l = 0, and where one leaves the cover every
        configuration is proven instead) or every configuration of the arm (``"every"``).

    Returns
    -------
    LawConvergence
    """
    t0 = time.perf_counter()
    name = "gradient" if isinstance(law, GradientILC) else "norm-optimal"
    if name == "norm-optimal" and np.any(np.asarray(law.s, dtype=float) > 0):
        return _plant_not_analysed(name, "||I - G_p H^-1 G^T Q_e||_Q <= 1",
                                   "with S > 0 the law converges to a balance of error and "
                                   "input; the error-norm condition is not its property")
    if name == "gradient" and law.step_rule == "conjugate":
        return _plant_not_analysed(
            name, "||e_(i+1)|| <= ||e_i|| on the plant",
            "the conjugate direction p_i = z_i + gamma_i p_(i-1) carries the earlier trials' "
            "errors, so the update is not a map of e_i alone and no step bound covers it; "
            "step_rule = 'line-search' with [ilc].max_step has a proven plant condition")
    check_choice("method", method, ("symbol", "lanczos"))
    check_choice("configurations", configurations, ("trial", "every"))
    line_beta = None  # the line search's step bound, for the Lanczos estimate at it
    if name == "gradient" and law.step_rule == "line-search":
        euclidean = law.max_step is not None and law.preconditioner is None
        if method == "symbol":
            res = _line_search_plant_condition(law, setup, configurations, t0)
            if res.status != "not analysed" or not euclidean:
                return res
            # the symbol does not analyse this loop: the estimate below, at the bound
        elif not euclidean:
            return _plant_not_analysed(
                name, "||I - beta G_p G^T||_2 <= 1 for every step of the line search",
                "the Lanczos estimate at the trial's size is made for a bounded line search "
                "along G^T e only (at beta = max_step; [ilc].max_step is "
                + ("not set" if law.max_step is None else "set, but the direction is the "
                   "preconditioned H^-1 G^T e") + ")")
        line_beta = law.max_step
    if method == "symbol" and line_beta is None:
        if name == "gradient":
            if step_size is None:
                shape0 = (setup.n_steps + 1, setup.n_joints)
                est0 = law.jacobian_norm(law.point(None), np.zeros(shape0))
                step_size = law.step_fraction / est0.norm**2
            opts: dict[str, Any] = {"step_size": step_size}
        else:
            opts = {"q_e": law.q_e, "r": law.r, "s": law.s,
                    "relaxation": law.schedule.fractions}
        if name == "gradient":
            around = (law.trial_map, law.point(None))
        else:
            zeros = np.zeros((setup.n_steps + 1, setup.n_joints))
            around = (law.solver.trial_map, TrialPoint(x0=law.x0, d=zeros, stages=law.stages,
                                                       params=law.params))
        cover = (_first_trial_in(trial_cover(setup), setup, around)
                 if configurations == "trial" else every_configuration())
        sym = plant_symbol_condition(setup.spec, name, configurations=cover, **opts)
        if sym.status != "not analysed":
            return dataclasses.replace(sym, reason=f"{sym.reason}; "
                                       f"{time.perf_counter() - t0:.3g} s in all")
    n, N = setup.n_joints, setup.n_steps
    shape = (N + 1, n)
    u0 = np.zeros(shape)
    tm_p = TrialMap(plant_rollout(setup), backend=backend)
    pt_p = TrialPoint(x0=setup.x0, d=np.zeros(shape), stages=setup.stages,
                      params=setup.params)
    # the observer's estimate in the plant's first trial, as the controller computes it
    x = tm_p.states(pt_p, u0)
    d = np.zeros(shape)
    if setup.observer.n_states and law.use_measured_disturbance:
        gain = setup.params[2 * n : 3 * n]
        d = np.asarray(setup.observer.output.map(N + 1)(
            x[:, :n].T, x[:, n : 2 * n].T, x[:, 2 * n :].T, gain)).T
    plant = JacobianOperator.from_trial_map(tm_p, pt_p, u0)
    pt = TrialPoint(x0=law.x0, d=d, stages=law.stages, params=law.params)
    around = ("both linearised around the plant's first trial (u_l = 0, no noise), the model "
              "driven by its observer estimate")
    if name == "norm-optimal":
        solver = law.solver
        gains = solver.gains(pt, u0, law.q_e, law.r, law.s)
        model = JacobianOperator(apply=lambda v: solver.jvp_from_gains(gains, v),
                                 apply_transpose=lambda w: solver.vjp_from_gains(gains, w),
                                 shape=shape)
        conv = norm_optimal_plant_convergence(
            law.q_e, law.r, model, plant, lambda v: solver.apply_inverse_hessian(gains, v),
            relaxation=law.schedule.fractions, iterations=lanczos_steps, rtol=1e-10,
            scope="plant of the file")
    else:
        if line_beta is None:
            est = law.jacobian_norm(pt, u0)
            beta = law.step_fraction / est.norm**2
        else:
            beta = line_beta
        conv = dataclasses.replace(
            gradient_convergence(beta, JacobianOperator.from_trial_map(law.trial_map, pt, u0),
                                 plant=plant, iterations=lanczos_steps),
            scope="plant of the file")
        if line_beta is not None:  # ||I - beta G_p G^T|| is convex in beta, 1 at beta = 0
            conv = dataclasses.replace(conv, reason=(
                f"at the line search's largest step beta = max_step = {beta:.6g}; the norm is "
                "convex in beta and 1 at beta = 0, so a value <= 1 there is one at every "
                f"smaller step; {conv.reason}"))
    return dataclasses.replace(conv, reason=f"{conv.reason}; {around}; "
                               f"{time.perf_counter() - t0:.3g} s")


def _line_search_plant_condition(law: GradientILC, setup: TrialSetup, configurations: str,
                                 t0: float) -> LawConvergence:
    """The plant condition of the gradient law's line search: proven for every step in
    (0, max_step] (:func:`rcopt.learning.plant_symbol.plant_symbol_analysis` with
    ``step_range``; the preconditioned direction as the norm-optimal update with the step as
    its fraction); without ``max_step`` not analysed, the reason naming the largest bound
    that would be proven (:func:`rcopt.learning.plant_symbol.largest_proven_step`)."""
    pre = law.preconditioner is not None
    kind = "norm-optimal" if pre else "gradient"
    cond = ("||e_(i+1)|| <= ||e_i|| on the plant for every step in (0, max_step] "
            "(sup sigma < 1 - margin; frozen, long horizon)")
    weights = {"q_e": law.preconditioner_q_e, "r": law.preconditioner_r} if pre else {}
    cover = (_first_trial_in(trial_cover(setup), setup, (law.trial_map, law.point(None)))
             if configurations == "trial" else every_configuration())
    where = "H^-1 G^T e" if pre else "G^T e"
    if law.max_step is None:  # a coarse search for the hint ("auto" searches to 5 %)
        found = largest_proven_step(setup.spec, kind, configurations=cover, rtol=0.25,
                                    max_cells=50_000, **weights)
        hint = (f"set [ilc].max_step = {found.step:.4g} or 'auto' for a proven condition "
                f"({found.reason})" if found.step is not None
                else f"no step bound is proven either: {found.reason}")
        return _plant_not_analysed(
            "gradient", cond, "the line-search step depends on each trial's error and is not "
            f"bounded (no [ilc].max_step); the condition is proven for every step along {where} "
            f"in (0, max_step] at once: {hint}; {time.perf_counter() - t0:.3g} s in all")
    if pre and not law.max_step < 2.0:
        return _plant_not_analysed(
            "gradient", cond, f"max_step = {law.max_step:g} along H^-1 G^T e: at a step "
            "fraction of 2 the frozen model's own gain reaches 2 (not monotone on the model "
            "either); expected max_step < 2 with the preconditioner")
    opts: dict[str, Any] = (
        {"relaxation": law.max_step, **weights, "s": 0.0} if pre else {"step_size": law.max_step})
    sym = plant_symbol_condition(setup.spec, kind, configurations=cover, step_range=True,
                                 **opts)
    if sym.status == "not analysed":
        return dataclasses.replace(sym, law="gradient", condition=cond)
    reason = (f"each step cut to beta <= max_step = {law.max_step:.6g}"
              + (f" ({law.max_step_note})" if law.max_step_note else "")
              + (" (the norm-optimal update with the step as its fraction: Q_e = "
                 f"{np.ravel(law.preconditioner_q_e).tolist()}, R = "
                 f"{np.ravel(law.preconditioner_r).tolist()}, S = 0)" if pre else "")
              + f"; {sym.reason}")
    if not sym.holds:
        found = largest_proven_step(setup.spec, kind, configurations=cover, **weights)
        if found.step is not None:
            reason += f"; the largest bound proven: {found.step:.4g} ({found.reason})"
    return dataclasses.replace(sym, law="gradient", condition=cond,
                               reason=f"{reason}; {time.perf_counter() - t0:.3g} s in all")


def certify_law(report: Any, spec: ProblemSpec, *, setup: TrialSetup | None = None,
                backend: str = "auto", finite_trial: bool = False) -> Any:
    """The certificate of ``spec`` for the learning law that runs.

    ``report`` is :func:`rcopt.certificate.certify_problem`'s (the PD law's ILC analysis).
    For ``[ilc].law = "pd"``, or a report that is not a
    :class:`~rcopt.certificate.StabilityReport` (a URDF arm's box certificate), it is returned
    unchanged; otherwise :func:`rcopt.certificate.with_learning_law` with
    :func:`law_conditions`: the law's own conditions decide the learning part.
    ``finite_trial`` adds the plant condition's estimate at the trial's size
    (:attr:`LawConditions.finite_trial`; ``rcopt verify --finite-trial``): refused for the
    PD law, whose certificate analyses the finite trial already.
    """
    if finite_trial:
        check_finite_trial(spec)
    if spec.ilc.law == "pd" or not isinstance(report, StabilityReport):
        return report
    return with_learning_law(report, law_conditions(spec, setup=setup, backend=backend,
                                                    finite_trial=finite_trial))


def check_finite_trial(spec: ProblemSpec) -> None:
    """Refuse ``--finite-trial`` for the PD law (before any work): its certificate is of the
    finite trial already.

    Raises
    ------
    InputError
        When ``[ilc].law`` is ``"pd"``.
    """
    if spec.ilc.law == "pd":
        raise InputError(
            f"--finite-trial with {spec.source}: [ilc].law = 'pd'; the PD law's certificate "
            "is of the finite trial already (its lifted bound or symbol); expected [ilc].law "
            "= 'gradient' or 'norm-optimal', or leave --finite-trial out.")


def _plant_not_analysed(law: str, condition: str, reason: str) -> LawConvergence:
    """The law's condition with the plant's trial map, not analysed (``reason`` says why)."""
    return LawConvergence(law=law, condition=condition, value=float("nan"), limit=1.0,
                          margin=float("nan"), holds=False, scope="plant of the file",
                          status="not analysed", reason=reason)
