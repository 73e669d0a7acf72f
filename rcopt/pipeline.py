"""The whole design flow in one call: problem -> references -> ILC trials -> certificate -> C.

:func:`design` is the one place that knows the order of the stages (house style: "the one
module that knows the whole flow"); every stage itself lives in its own module:

=============  ==========================================================  =================
stage          what it does                                                module
=============  ==========================================================  =================
model          the nominal arm (for drawing the arm and nominal torques)   :mod:`rcopt.dynamics`
reference      the design NLP of each spline method (IPOPT)                :mod:`rcopt.trajectory`
metrics        jerk and smoothness of each reference                       :mod:`rcopt.splines`
simulation     the repetitive controller, trial after trial, on the plant  :mod:`rcopt.simulation`
stability      LMI certificates and lifted ILC convergence                 :mod:`rcopt.certificate`
codegen        the controller as a C99 package (optional)                  :mod:`rcopt.codegen`
=============  ==========================================================  =================

The report (:func:`rcopt.report.write_report`, the layer above this module) is written from
the :class:`DesignResult` afterwards, so that a design can be inspected, or reported twice,
without running it again. The verdict (:attr:`DesignResult.success`,
:meth:`DesignResult.verdict_lines`) and the summary rows (:meth:`DesignResult.summary_rows`)
are decided here, once, for the terminal, the report and the exit code of ``rcopt design``.

The method ``"rational"`` has no symbolic construction for the design NLP: it is built with
``solve=False`` (inverse kinematics of the timed path at the knots, interpolated), so its row
in the report has no IPOPT status, and it cannot use the ``"optimized"`` placement.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np

from rcopt._background import WorkerError
from rcopt._validation import check_choice, check_scalar
from rcopt.arms import model_arm
from rcopt.box_certificate import BoxCertificate, task_joint_box
from rcopt.certificate import StabilityReport, certify_problem, certify_urdf, prepare_certificate
from rcopt.codegen import CHECK_RTOL, build_package, check_example
from rcopt.errors import (
    CompilerNotFoundError,
    DivergenceError,
    InputError,
    RcoptError,
    SolverError,
)
from rcopt.law_comparison import (
    LATER_TRIALS_NOT_CHECKED,
    LawComparison,
    certify_law,
    compare_laws,
    law_conditions,
)
from rcopt.problem import PLACEMENTS, SPLINE_METHODS, ProblemSpec
from rcopt.q_filter import resolve_q_filter
from rcopt.robot import RobotModel
from rcopt.simulation import SimulationResult, simulate
from rcopt.splines import Trajectory, TrajectoryMetrics, trajectory_metrics
from rcopt.trajectory import (
    HEARTBEAT_S,
    DesignObjective,
    ReferenceDesign,
    SolverStats,
    design_reference,
)
from rcopt.trial import TrialSetup, trial_setup

if TYPE_CHECKING:  # pragma: no cover
    from rcopt._background import Task, Worker

__all__ = [
    "STAGES",
    "StageEvent",
    "PlacementOutcome",
    "MethodResult",
    "CodegenOutcome",
    "DesignResult",
    "design",
]

#: The stages of :func:`design`, in order (``StageEvent.stage`` is one of them).
STAGES = ("model", "reference", "metrics", "simulation", "stability", "codegen")


@dataclass(frozen=True, kw_only=True)
class StageEvent:
    """One step of progress through :func:`design`, passed to the ``progress`` callback."""

    stage: str
    """One of :data:`STAGES`, or ``"laws"``: the learning laws compared (``design(laws=...)``;
    its time counts in the simulation stage's)."""
    method: str | None
    """The spline method the stage works on, or None for a stage of the whole design."""
    state: str
    """``"start"``, ``"done"`` or ``"skipped"``."""
    elapsed_s: float | None = None
    """Wall time of the stage when it is done, s."""
    message: str = ""
    """A short result, e.g. ``"Solve_Succeeded, 7 iterations"``."""

    def line(self) -> str:
        """The event as one line for a terminal, e.g. ``"[reference cubic] done in 6.2 s: ..."``."""
        label = self.stage if self.method is None else f"{self.stage} {self.method}"
        if self.state == "start":
            return f"[{label}] ..."
        took = "" if self.elapsed_s is None else f" in {self.elapsed_s:.2f} s"
        tail = f": {self.message}" if self.message else ""
        return f"[{label}] {self.state}{took}{tail}"


@dataclass(frozen=True, kw_only=True)
class PlacementOutcome:
    """The design NLP of one method with one control-point placement (for comparisons)."""

    placement: str
    """``"uniform"``, ``"nonuniform"`` or ``"optimized"``."""
    objective: DesignObjective | None
    """Its objective terms (None when the solve failed)."""
    solver: SolverStats | None
    """IPOPT's report (None when the solve failed before IPOPT reported)."""
    error: str | None = None
    """The error message when the design failed, else None."""
    wall_s: float = 0.0
    """Wall time of the whole design call, s."""


@dataclass(frozen=True, kw_only=True)
class MethodResult:
    """Everything :func:`design` found for one spline method."""

    method: str
    """The spline method (``"rest_to_rest"`` for a problem with a ``[joint_path]``)."""
    reference: ReferenceDesign
    """The designed reference, its knots and IPOPT's report."""
    simulation: SimulationResult
    """The trials run on this reference (up to the diverging trial when ``diverged_at``)."""
    metrics: TrajectoryMetrics | None
    """Jerk and smoothness metrics of the reference (None when it is not a spline)."""
    converged_ratio: float
    """The learning counts as converged when the last trial's RMS error is at most this
    fraction of the first trial's (``[ilc].converged_ratio``)."""
    diverged_at: int | None = None
    """The trial at which the learning iteration diverged, or None."""
    divergence_message: str | None = None
    """The divergence guard's message when ``diverged_at`` is set."""
    placements: Mapping[str, PlacementOutcome] = field(default_factory=dict)
    """The other placements' designs when a comparison was asked for, by placement."""
    timings_s: Mapping[str, float] = field(default_factory=dict)
    """Wall time of this method's stages (``reference``, ``metrics``, ``simulation``), s."""
    reference_note: str = ""
    """Why the reference was not designed by the NLP although the method has one (a URDF arm
    whose design NLP IPOPT stopped without a solution, :data:`URDF_FALLBACK_STATUSES`: inverse
    kinematics at the knots instead; IPOPT's message), else ``""``."""

    @property
    def n_trials(self) -> int:
        """Trials run (fewer than asked when the learning diverged)."""
        return int(self.simulation.n_trials)

    @property
    def rms_first_rad(self) -> float:
        """RMS tracking error of the first trial, rad."""
        return float(self.simulation.rms_rad[0])

    @property
    def rms_last_rad(self) -> float:
        """RMS tracking error of the last trial run, rad."""
        return float(self.simulation.rms_rad[-1])

    @property
    def ratio(self) -> float:
        """Last trial's RMS error over the first's (NaN for a perfect first trial)."""
        first = self.rms_first_rad
        return self.rms_last_rad / first if first > 0 else float("nan")

    @property
    def rms_falling(self) -> bool:
        """True when every trial's RMS error is below the one before (and there are two)."""
        r = np.asarray(self.simulation.rms_rad)
        return bool(r.size > 1 and np.all(np.diff(r) < 0))

    @property
    def rms_jerk(self) -> float | None:
        """Largest per-joint RMS jerk of the reference, rad/s^3 (None without metrics)."""
        return None if self.metrics is None else float(np.max(self.metrics.rms_jerk))

    @property
    def max_limit_ratio(self) -> float | None:
        """Largest |value| / limit of the reference's velocity, acceleration and nominal torque
        on the simulation's sample grid (:attr:`rcopt.trajectory.DesignObjective.max_limit_ratio`);
        None when it was not checked (no such limits, a reference interpolated without the
        design NLP, or one given as a joint path)."""
        return self.reference.max_limit_ratio

    @property
    def limits_met(self) -> bool:
        """False when the dense check finds a limit of ``[design.limits]`` exceeded (by more
        than :data:`rcopt.trajectory.LIMIT_RATIO_TOL`); True when it holds or was not checked
        (:attr:`rcopt.trajectory.ReferenceDesign.limits_met`)."""
        return bool(self.reference.limits_met)

    @property
    def verdict(self) -> str:
        """``"converged"``, ``"improving"``, ``"not converging"`` or ``"diverged"``.

        "converged": last RMS <= :attr:`converged_ratio` x first; "improving": last < first.
        """
        if self.diverged_at is not None:
            return "diverged"
        ratio = self.ratio
        if np.isfinite(ratio) and ratio <= self.converged_ratio:
            return "converged"
        if np.isfinite(ratio) and ratio < 1.0:
            return "improving"
        return "not converging"


@dataclass(frozen=True, kw_only=True)
class CodegenOutcome:
    """What the codegen stage produced."""

    status: str
    """``"checked"`` (generated, compiled, and the example's RMS errors agree with Python's to
    :data:`rcopt.codegen.CHECK_RTOL`), ``"not compiled"`` (generated, but no C compiler was
    found: neither built nor checked) or ``"failed"`` (generation, the build or the example
    failed, or the example disagrees with Python)."""
    message: str
    """One line: what was generated and checked, or what was not done and why."""
    method: str | None = None
    """The spline method whose reference (and last trial's learning input) was compiled in."""
    files: Mapping[str, bytes] = field(default_factory=dict, repr=False)
    """The generated files by path relative to the package folder (the report writes them to
    ``codegen/``)."""
    wall_s: float = 0.0
    """Wall time of the stage, s."""


def _pick_best(methods: Iterable[MethodResult]) -> MethodResult | None:
    """The lowest last-trial RMS error among the methods that did not diverge, taken from
    those that meet the limits when any does."""
    ok = [m for m in methods if m.diverged_at is None]
    pool = [m for m in ok if m.limits_met] or ok
    return min(pool, key=lambda m: m.rms_last_rad) if pool else None


def _g(x: float | None, spec: str = ".3g") -> str:
    """A number for a table cell: ``"-"`` for None and non-finite values."""
    if x is None or not math.isfinite(x):
        return "-"
    return format(x, spec)


def _and(words: Sequence[str]) -> str:
    """``"a"``, ``"a and b"``, ``"a, b and c"``."""
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


@dataclass(frozen=True, kw_only=True)
class DesignResult:
    """The outcome of :func:`design`: per method, the stability report, codegen, timings."""

    spec: ProblemSpec
    """The problem designed."""
    arm: RobotModel
    """The nominal model (``spec.robot``), for drawing and nominal torques."""
    placement: str
    """The control-point placement used."""
    iterations: int
    """Number of trials asked for per method."""
    methods: Mapping[str, MethodResult]
    """Per method, in the order they ran."""
    stability: StabilityReport | BoxCertificate | None
    """Certificates of the error system and the learning law (independent of the method): a
    planar arm's :class:`rcopt.certificate.StabilityReport`, a URDF arm's
    :class:`rcopt.box_certificate.BoxCertificate` (over its joint box, as ``rcopt verify``
    gives it); None when the certificate refuses the file (``stability_note`` says why)."""
    codegen: CodegenOutcome | None
    """The C package, or None when the stage was skipped."""
    timings_s: Mapping[str, float]
    """Wall time per stage summed over methods, and ``total`` (the whole of :func:`design`), s."""
    started_utc: str
    """When the design started, ISO 8601 UTC."""
    stability_note: str = ""
    """Why there is no certificate (``stability`` is None), else ``""``."""
    laws: LawComparison | None = None
    """The learning laws compared on the best method's trials (``design(laws=...)``), or
    None."""
    background_stages: tuple[str, ...] = ()
    """The stages that ran in a background process, beside the others (``("stability",)``
    with a ``worker``): their :attr:`timings_s` are their own wall times there, so the
    stages' times add up to more than ``timings_s["total"]``."""

    @property
    def task(self) -> str:
        """The task's name."""
        return self.spec.task.name

    @property
    def converged_ratio(self) -> float:
        """The threshold of the "converged" verdict (``[ilc].converged_ratio``)."""
        return float(self.spec.ilc.converged_ratio)

    @property
    def converged(self) -> bool:
        """Every method's learning converged (see :attr:`MethodResult.verdict`)."""
        return all(m.verdict == "converged" for m in self.methods.values())

    @property
    def certified(self) -> bool:
        """The stability report certifies the design (False without a certificate)."""
        return self.stability is not None and bool(self.stability.certified)

    @property
    def best_method(self) -> str | None:
        """The method with the lowest last-trial RMS error among those that did not diverge,
        chosen among the methods that meet the limits (:attr:`MethodResult.limits_met`) when
        any does; None when every method diverged. It is the one the codegen stage compiles."""
        best = _pick_best(self.methods.values())
        return None if best is None else best.method

    @property
    def smoothest_method(self) -> str | None:
        """The method whose reference has the lowest RMS jerk (None without jerk metrics)."""
        ok = [m for m in self.methods.values() if m.rms_jerk is not None]
        if not ok:
            return None
        return min(ok, key=lambda m: m.rms_jerk or 0.0).method

    @property
    def methods_exceeding_limits(self) -> list[str]:
        """The methods whose reference exceeds ``[design.limits]`` between sample points."""
        return [m.method for m in self.methods.values() if not m.limits_met]

    @property
    def success(self) -> bool:
        """Whether the design counts as a success (``rcopt design`` exits 0 exactly then):
        every method converged, the design is certified, and the best method meets the
        limits."""
        best = self.best_method
        return (
            self.converged and self.certified and best is not None
            and self.methods[best].limits_met
        )

    def stability_verdict(self) -> str:
        """The certificate's verdict line (:meth:`StabilityReport.verdict_line`), or ``"NOT
        CERTIFIED (no certificate: ...)"`` when there is none."""
        if self.stability is None:
            return f"NOT CERTIFIED (no certificate: {self.stability_note.rstrip('.')})"
        return self.stability.verdict_line()

    def _trials(self) -> str:
        """How many trials ran: ``"80 trials"``, or what was asked and where it stopped."""
        stopped = [m for m in self.methods.values() if m.n_trials != self.iterations]
        if not stopped:
            return f"{self.iterations} trials"
        return f"{self.iterations} trials asked; " + ", ".join(
            f"{m.method} stopped at trial {m.n_trials}" for m in stopped
        )

    def verdict_lines(self) -> list[tuple[bool, str]]:
        """The verdict as (ok, sentence) pairs: learning, stability, limits, best method and
        C code (the report's verdict box; the terminal summary prints those not ok).

        Each sentence says what it covers: the trials run, the certificate's parts, the
        references whose limits were checked.
        """
        lines = [self._learning_line(), self._stability_line()]
        reference = self._reference_line()
        if reference is not None:
            lines.append(reference)
        limits = self._limits_line()
        if limits is not None:
            lines.append(limits)
        lines.append(self._best_line())
        cg = self.codegen
        if cg is not None:
            lines.append((cg.status == "checked", f"C code: {cg.status}: {cg.message}."))
        return lines

    def _learning_line(self) -> tuple[bool, str]:
        ms = list(self.methods.values())
        n_conv = sum(m.verdict == "converged" for m in ms)
        ratios = [m.ratio for m in ms if m.diverged_at is None and math.isfinite(m.ratio)
                  and m.ratio > 0]
        factor = 1 / max(ratios) if ratios else None
        fall = "" if factor is None or factor <= 1 else (
            f"; the RMS error falls by a factor of {factor:,.0f} or more" if factor >= 100
            else f"; the RMS error falls by a factor of {factor:.3g} or more"
        )
        others = [f"{m.method} diverged at trial {m.diverged_at}"
                  for m in ms if m.verdict == "diverged"]
        for verdict, how in (("improving", "improving, but above"), ("not converging",
                                                                     "not converging, against")):
            slow = [m for m in ms if m.verdict == verdict]
            if slow:
                others.append(
                    f"{_and([m.method for m in slow])} {how} [ilc].converged_ratio = "
                    f"{self.converged_ratio:g} (last / first RMS error "
                    f"{', '.join(_g(m.ratio) for m in slow)})"
                )
        stopped = any(m.n_trials != self.iterations for m in ms)
        over = f"({self.iterations} trials asked)" if stopped else f"over {self.iterations} trials"
        return (
            self.converged,
            f"Learning: {n_conv} of {len(ms)} methods converged {over}{fall}"
            + ("" if not others else "; " + "; ".join(others)) + ".",
        )

    def _stability_line(self) -> tuple[bool, str]:
        # the numbers, and where it is not certified the ILC verdict once and the reasons
        # (each names its part: "decay LMI: ...", "learning law, joint 1: ...")
        s = self.stability
        if s is None:
            return False, f"Stability: NOT CERTIFIED: {self.stability_note.rstrip('.')}."
        if isinstance(s, BoxCertificate):  # a URDF arm, over its joint box
            return self._box_stability_line(s)
        decay = f"decay alpha = {_g(s.decay.alpha, '.4g')} 1/s"
        gain = f"ISS gain gamma = {_g(s.gain_block.gamma, '.4g')} (P = blkdiag(P1, P2))"
        # the verdict with its scope (and the parts that cover less), then the nominal numbers
        head = s.verdict_line()
        if s.certified:
            return True, (f"Stability: {head}: nominal {decay}, {gain}, ILC {s.ilc.verdict}"
                          + _cover_clause(s) + ".")
        held = [text for cert, text in ((s.decay, decay), (s.gain_block, gain)) if cert.certified]
        return False, (
            f"Stability: {head}: nominal ILC {s.ilc.verdict}; {'; '.join(s.reasons)}"
            + ("" if not held else f"; certified for the nominal model: {', '.join(held)}")
            + _cover_clause(s) + "."
        )

    def _box_stability_line(self, s: BoxCertificate) -> tuple[bool, str]:
        # the scoped verdict of rcopt verify, the proven numbers, and what is not certified
        held = []
        if s.rho is not None and s.rho.proven:
            held.append(f"rho = eig(M_p^-1 M_n) in [{s.rho.rho_min:.4g}, {s.rho.rho_max:.4g}] "
                        "proven over the box")
        if s.decay is not None and s.decay.certified and (s.rho is None or s.rho.proven):
            held.append(f"decay alpha = {_g(s.decay.alpha, '.4g')} 1/s")
        if s.learning.get("certified"):
            held.append(f"ILC {s.learning['verdict']}")
        numbers = "" if not held else ": " + ", ".join(held)
        if s.certified:
            return True, f"Stability: {s.verdict_line()}{numbers}."
        return False, (f"Stability: {s.verdict_line()}{numbers}; "
                       + "; ".join(r.rstrip(".") for r in s.reasons) + ".")

    def _reference_line(self) -> tuple[bool, str] | None:
        # methods whose reference is IK at the knots although they have a design NLP
        noted = [m for m in self.methods.values() if m.reference_note]
        if not noted:
            return None
        notes = list(dict.fromkeys(m.reference_note for m in noted))
        return (False, f"Reference: {_and([m.method for m in noted])} interpolated from inverse "
                       "kinematics at the knots, not designed by the NLP (so neither optimised "
                       f"nor checked against [design.limits]): "
                       f"{'; '.join(n.rstrip('.') for n in notes)}.")

    def _limits_line(self) -> tuple[bool, str] | None:
        # the dense check of each reference between the NLP's sample points
        ms = list(self.methods.values())
        checked = [m for m in ms if m.max_limit_ratio is not None]
        best = self.best_method
        if not checked:
            return None
        over_limit = [m for m in checked if not m.limits_met]
        unchecked = [m.method for m in ms if m.max_limit_ratio is None]
        if not over_limit:
            worst = max(m.max_limit_ratio or 0.0 for m in checked)
            who = ("every reference meets" if not unchecked else
                   _and([m.method for m in checked])
                   + (" meets" if len(checked) == 1 else " meet"))
            return (True, f"Limits: {who} [design.limits] (largest |value| / limit "
                          f"{worst:.3g}, on the simulation's sample grid)"
                          + ("" if not unchecked else f"; {_and(unchecked)} not checked")
                          + ".")
        parts = [f"{m.method} by {100 * ((m.max_limit_ratio or 1.0) - 1):.2g} %"
                 for m in over_limit]
        verb = "exceeds" if len(over_limit) == 1 else "exceed"
        tail = (
            "; no method meets them, so the best method is chosen among those that "
            "exceed them" if best is not None and not self.methods[best].limits_met
            else f"; {'it is' if len(over_limit) == 1 else 'they are'} not chosen as "
            "the best method"
        )
        return (False, f"Limits: {_and(parts)} {verb} [design.limits] between "
                       f"sample points{tail}.")

    def _best_line(self) -> tuple[bool, str]:
        best = self.best_method
        if best is not None:
            m = self.methods[best]
            smooth = self.smoothest_method
            extra = "" if smooth in (None, best) else f"; smoothest reference: {smooth}"
            percent = ", ".join(_g(float(p)) for p in m.simulation.rms_percent[-1])
            return (
                m.limits_met,
                f"Best method: {best} (last-trial RMS error {m.rms_last_rad:.3g} rad; per joint "
                f"{percent} % of the range of motion){extra}"
                + ("" if m.limits_met else "; it exceeds [design.limits]") + ".",
            )
        return False, "Best method: none (every method diverged)."

    def summary_rows(self) -> list[dict[str, Any]]:
        """One dict per method with the numbers of the summary table (floats, not strings)."""
        rows = []
        for m in self.methods.values():
            obj = m.reference.objective
            solver = m.reference.solver
            rows.append({
                "method": m.method,
                "rms_first_rad": m.rms_first_rad,
                "rms_last_rad": m.rms_last_rad,
                "ratio": m.ratio,
                "rms_jerk": m.rms_jerk,
                "path_error": None if obj is None else obj.path_error,
                "max_limit_ratio": m.max_limit_ratio,
                "limits_met": m.limits_met,
                "ipopt_status": None if solver is None else solver.status,
                "ipopt_iterations": None if solver is None else solver.iterations,
                "ipopt_s": None if solver is None else solver.wall_s,
                "n_trials": m.n_trials,
                "verdict": m.verdict,
                "diverged_at": m.diverged_at,
            })
        return rows

    def summary(self) -> str:
        """The terminal summary: the verdict line, a table of method by RMS error, jerk and
        limit ratio, and the verdict sentences that are not ok."""
        best = self.best_method or "none"
        head = (
            f"{self.task}: learning {'converged' if self.converged else 'NOT converged'} "
            f"({self._trials()}), stability {self.stability_verdict()}, "
            f"best method {best}"
        )
        cols = ("method", "first RMS rad", "last RMS rad", "ratio", "RMS jerk rad/s^3",
                "limit ratio", "verdict")
        table = [cols]
        for r in self.summary_rows():
            table.append((
                r["method"], f"{r['rms_first_rad']:.4g}", f"{r['rms_last_rad']:.4g}",
                _g(r["ratio"]), _g(r["rms_jerk"], ".4g"), _g(r["max_limit_ratio"]),
                r["verdict"]
                + ("" if r["diverged_at"] is None else f" at trial {r['diverged_at']}"),
            ))
        widths = [max(len(row[c]) for row in table) for c in range(len(cols))]
        lines = [head]
        for k, row in enumerate(table):
            lines.append("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip())
            if k == 0:
                lines.append("  ".join("-" * w for w in widths))
        lines += [f"ATTENTION: {text}" for ok, text in self.verdict_lines() if not ok]
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Codegen stage
# --------------------------------------------------------------------------------------------


def _run_codegen(spec: ProblemSpec, best: MethodResult, setup: TrialSetup) -> CodegenOutcome:
    """The C package of ``best``, from its own trials, compiled and checked as ``rcopt codegen``
    does; its files are kept in memory (the report writes them)."""
    t0 = time.perf_counter()
    what = f"the C99 package of the {best.method} design"
    try:
        # reuse, not recompute: the best method's reference and its last trial's u_l
        package = build_package(spec, setup=setup, simulation=best.simulation,
                                learning="simulation")
    except RcoptError as err:
        return CodegenOutcome(
            status="failed", message=f"{what} was not generated: " + " ".join(str(err).split()),
            method=best.method, wall_s=time.perf_counter() - t0,
        )
    files = dict(package.files)
    what += f" ({len(files)} files)"
    try:
        rel_sampled, rel_continuous = check_example(package)
    except CompilerNotFoundError:
        status = "not compiled"
        message = (f"no C compiler (looked for $CC, gcc, cc on PATH); {what} was generated but "
                   "neither built nor checked")
    except RcoptError as err:
        status = "failed"
        message = f"{what} was generated, but its check failed: " + " ".join(str(err).split())
    else:
        agree = max(rel_sampled, rel_continuous) <= CHECK_RTOL
        status = "checked" if agree else "failed"
        message = (f"{what} compiled and run: its trial agrees with the Python loop to "
                   f"{rel_sampled:.2g} and its --continuous trial with the simulation to "
                   f"{rel_continuous:.2g} relative"
                   + ("" if agree else f"; expected at most {CHECK_RTOL:g}"))
    return CodegenOutcome(status=status, message=message, method=best.method, files=files,
                          wall_s=time.perf_counter() - t0)


# --------------------------------------------------------------------------------------------
# The flow
# --------------------------------------------------------------------------------------------


def _certify_timed(
    spec: ProblemSpec, setup: TrialSetup | None, scope: str, robustness: bool
) -> tuple[tuple[StabilityReport | BoxCertificate | None, str], float]:
    """:func:`_certify` and its own wall time, s (what the stability stage reports when it
    runs in a background process, beside the other stages)."""
    t0 = time.perf_counter()
    certified = _certify(spec, setup=setup, scope=scope, robustness=robustness)
    return certified, time.perf_counter() - t0


def _stability_message(stab: StabilityReport | BoxCertificate | None, note: str) -> str:
    if stab is None:
        return f"not certified: {note}"
    if isinstance(stab, BoxCertificate):  # the scoped verdict of rcopt verify
        return stab.verdict_line() + ("" if stab.certified else ": " + "; ".join(stab.reasons))
    verdict = "certified" if stab.certified else "NOT certified: " + "; ".join(stab.reasons)
    # how many of the LMIs' solver answers came from the SDP solution cache (each re-checked)
    solves = cached = 0
    for c in (stab.decay, stab.gain_block, stab.gain_full):
        solves += int(c.stats.get("n_solves", 0))
        cached += int(c.stats.get("cached_solves", 0))
    for c in (stab.plant_decay, stab.plant_gain):
        if c is not None:
            solves, cached = solves + c.n_solves, cached + c.n_cached_solves
    return verdict + (f"; {cached} of {solves} LMI solves from the solution cache, re-checked"
                      if cached else "")


def _certificate_reads_the_reference(spec: ProblemSpec, scope: str) -> bool:
    """Whether the certificate depends on which method's trial it is given.

    :func:`rcopt.certificate.certify_problem` reads its ``setup`` for the ILC horizon
    (N = T / h: the designed duration with ``[design].free_duration``, else the file's), with
    a ``[controller].torque_limit`` for the torque the reference needs, and for the scopes
    ``"plant"`` and ``"set"`` for the reference's peak velocity and acceleration (the input
    bounds of the plant's gain LMI). Only for the scope ``"nominal"`` without either setting is
    the certificate of ``setup=None`` (the file's duration) the one of every method's trial,
    so that it can be computed before the best method is known. A URDF arm's
    (:func:`rcopt.certificate.certify_urdf`) reads the trial's horizon only where a Q-filter
    or delta >= 2 makes the finite-horizon lifted bound decide (:func:`_urdf_reads_the_horizon`),
    and that horizon is the file's unless ``[design].free_duration`` is on; its decay LMI has
    no input bounds. An ``[ilc].law`` other than ``"pd"`` reads the trial for either arm
    (:func:`rcopt.law_comparison.law_conditions`: the law's conditions on its reference).
    """
    free = spec.path is not None and spec.design.free_duration
    if spec.robot.is_urdf:
        return spec.ilc.law != "pd" or (free and _urdf_reads_the_horizon(spec))
    return free or spec.controller.torque_limit is not None or scope != "nominal"


def _urdf_reads_the_horizon(spec: ProblemSpec) -> bool:
    """Whether a URDF arm's certificate depends on the trial's duration: with a Q-filter or
    delta = round(Delta / h) >= 2 its learning law is decided by the lifted bound on the
    trial's N = T / h samples; otherwise by the symbol bound, which covers every horizon."""
    delta = int(round(spec.ilc.Delta_s / spec.simulation.sample_time_s))
    return spec.ilc.q_filter_cutoff_hz is not None or delta >= 2


def _check_methods(spec: ProblemSpec, methods: Sequence[str] | None, placement: str) -> list[str]:
    if spec.joint_path is not None:
        return ["rest_to_rest"]
    chosen = list(spec.trajectory.methods if methods is None else methods)
    if isinstance(methods, str) or not chosen:
        raise InputError(
            f"methods = {methods!r}; expected a non-empty list of spline methods from "
            f"{', '.join(SPLINE_METHODS)}."
        )
    out: list[str] = []
    for m in chosen:
        check_choice("method", m, SPLINE_METHODS)
        if m not in out:
            out.append(m)
    if "rational" in out and placement == "optimized":
        raise InputError(
            "method 'rational' with placement 'optimized': the rational spline has no symbolic "
            "construction for the design NLP; expected placement 'uniform' or 'nonuniform', or "
            "leave 'rational' out of the methods."
        )
    return out


#: IPOPT's statuses of a design NLP that stopped without a solution for a numerical reason
#: (an iteration or time budget, a failed restoration phase, a step it could not compute) on
#: which a URDF arm's reference falls back to inverse kinematics at the knots. Not in the list,
#: and so raised: a problem IPOPT proved infeasible (``Infeasible_Problem_Detected``: a limit
#: that cannot be met), an interrupt (``NonIpopt_Exception_Thrown``) and every
#: :class:`InputError` (an unreachable or singular waypoint, a velocity or acceleration limit
#: the path's fixed instants rule out, a bad setting).
URDF_FALLBACK_STATUSES = (
    "Maximum_Iterations_Exceeded",
    "Maximum_CpuTime_Exceeded",
    "Maximum_WallTime_Exceeded",
    "Restoration_Failed",
    "Error_In_Step_Computation",
    "Search_Direction_Becomes_Too_Small",
)


def _design_reference(
    spec: ProblemSpec, method: str, placement: str, heartbeat_s: float | None = HEARTBEAT_S
) -> tuple[ReferenceDesign, str]:
    """The reference of one method, and why the design NLP's was not used where it exists.

    A planar arm's reference is the design NLP's (``rational`` and a ``[joint_path]`` have
    none), and every failure is raised. A URDF arm's is the design NLP's too; only where IPOPT
    stops without a solution for a numerical reason (:data:`URDF_FALLBACK_STATUSES`: the
    6-joint NLP is not convex, and its start, inverse kinematics at the knots, already follows
    the path) is the reference that start, interpolated (``solve=False``; "optimized" falls
    back to "nonuniform", whose knots need no NLP), with IPOPT's message as the note. An
    :class:`InputError` (an unreachable waypoint, an infeasible limit) and a problem IPOPT
    proves infeasible are raised, as for a planar arm.
    """
    if method in ("rational", "rest_to_rest"):
        return design_reference(spec, None if method == "rest_to_rest" else method,
                                placement=placement, solve=False), ""
    if not spec.robot.is_urdf:
        return design_reference(spec, method, placement=placement,
                                heartbeat_s=heartbeat_s), ""
    try:
        return design_reference(spec, method, placement=placement,
                                heartbeat_s=heartbeat_s), ""
    except SolverError as err:
        if err.status not in URDF_FALLBACK_STATUSES:
            raise
        quick = "nonuniform" if placement == "optimized" else placement
        ref = design_reference(spec, method, placement=quick, solve=False)
        return ref, " ".join(str(err).split())


def _certify(
    spec: ProblemSpec, *, setup: TrialSetup | None, scope: str, robustness: bool
) -> tuple[StabilityReport | BoxCertificate | None, str]:
    """The certificate, and a note where there is none.

    A planar arm's is :func:`rcopt.certificate.certify_problem`'s, with the law that runs
    deciding (:func:`rcopt.law_comparison.certify_law`); its refusals are raised. A URDF arm's
    is :func:`rcopt.certificate.certify_urdf`'s, the one ``rcopt verify`` gives, over the task's
    joint box (:func:`rcopt.box_certificate.task_joint_box`: the joint range of the path's
    inverse kinematics with a margin; :func:`_stay_in_box` checks the trials stay in it) for a
    ``[path]``, else over the URDF's; of ``setup`` it reads the duration only, the horizon of
    the lifted bound with a Q-filter or delta >= 2 (:func:`_urdf_reads_the_horizon`), and
    ``robustness`` does not enter; with an ``[ilc].law`` other than ``"pd"`` that law's own
    conditions (:func:`rcopt.law_comparison.law_conditions`, on ``setup``'s trial) must hold
    too, as ``rcopt verify`` has it.
    None and the reason when a URDF arm's certificate refuses the file (an
    :class:`InputError`).
    """
    if spec.robot.is_urdf:
        try:
            joints = None if spec.path is None else task_joint_box(spec)
            box = certify_urdf(spec, scope=scope, box=joints, setup=setup)
        except InputError as err:
            return None, " ".join(str(err).split())
        if spec.ilc.law != "pd":
            cond = law_conditions(spec, setup=setup)
            if not cond.holds:
                box = dataclasses.replace(box, certified=False, reasons=(
                    *box.reasons, f"[ilc].law = {spec.ilc.law!r}: " + "; ".join(cond.lines())))
        return box, ""
    # the margins of a lifted-bound design take minutes: rcopt verify --robustness has them
    report = certify_problem(spec, setup=setup, scope=scope, robustness=robustness,
                             robustness_lifted=False)
    return certify_law(report, spec, setup=setup), ""  # the law that runs decides


def _stay_in_box(
    stab: StabilityReport | BoxCertificate | None, methods: Mapping[str, MethodResult]
) -> StabilityReport | BoxCertificate | None:
    """A URDF arm's certificate over the task's joint box, with the check that it covers the
    design: every method's reference and its first and last trials (the plant's q at every
    sample) stay in the box. Where one leaves it, the certificate is not a certificate of
    that design: ``certified`` is False and a reason names the method, the signal and where;
    where all stay in, the coverage says so. Any other certificate is returned as it is."""
    if not isinstance(stab, BoxCertificate) or stab.rho is None or not methods:
        return stab
    box = stab.rho.box
    if box.label == "its joint box":  # the URDF's whole box covers every configuration
        return stab
    left = []
    for m in methods.values():
        for what, sig in (("reference", m.simulation.first.q_r),
                          (f"trial {m.simulation.first.trial}", m.simulation.first.q),
                          (f"trial {m.simulation.last.trial}", m.simulation.last.q)):
            q = np.asarray(sig, dtype=float)
            out = np.flatnonzero(~box.contains(q))
            if out.size:
                k = int(out[0])
                t = float(np.asarray(m.simulation.first.t)[k])
                left.append(f"{m.method}'s {what} leaves {box.label} at t = {t:.3g} s "
                            f"(q = {np.round(q[k], 3).tolist()} rad; the box: {box.describe()})")
                break
    if left:
        return dataclasses.replace(stab, certified=False, reasons=(*stab.reasons, *left))
    stays = (f"the references of {_and(list(methods))} and their first and last trials stay "
             "in it (checked at every sample)")
    return dataclasses.replace(stab, coverage=(*stab.coverage, ("task's joint box", stays)))


def _trials_in_cover(
    stab: StabilityReport | BoxCertificate | None, best: MethodResult | None
) -> StabilityReport | BoxCertificate | None:
    """The certificate with the check of the trials against its plant condition's cover.

    A gradient or norm-optimal law's plant condition is proven over the configurations of the
    certified trial (the best method's: :func:`rcopt.law_comparison.law_conditions`,
    ``law["cover"]``); its simulation checked every trial against the same cover
    (:attr:`rcopt.simulation.SimulationResult.cover_check`). The law's part gets
    ``"trials_in_cover"``: the method, the trials 1..k the proof covers and the sentence, or,
    where the simulation's cover is not the proven one, nothing. The verdict is unchanged (the
    plant condition does not certify: it is the long-horizon symbol's); a trial that leaves
    the cover narrows what the proof covers, it does not fail the run."""
    if not isinstance(stab, StabilityReport) or stab.law is None or best is None:
        return stab
    proven, check = stab.law.get("cover"), best.simulation.cover_check
    if proven is None or check is None:
        return stab
    c = check.cover
    if not (abs(c.theta2_min_rad - proven["theta2_min_rad"]) <= 1e-12
            and abs(c.theta2_max_rad - proven["theta2_max_rad"]) <= 1e-12):
        return stab
    # what rcopt verify leaves to the simulation is now checked: it moves to "checked"
    later = [t for t in stab.law["not_checked"] if t.startswith(LATER_TRIALS_NOT_CHECKED)]
    law = {**stab.law, "trials_in_cover": {"method": best.method, **check.as_dict()},
           "checked": [*stab.law["checked"], f"the simulated trials of {best.method} against "
                       f"the plant condition's cover: {check.line()}"],
           "not_checked": [t for t in stab.law["not_checked"] if t not in later]}
    return dataclasses.replace(stab, law=law)


def _cover_clause(s: StabilityReport) -> str:
    """The verdict's words where a simulated trial left the plant condition's cover (what the
    proof then covers); "" when every trial stayed in it or nothing was checked."""
    tc = (s.law or {}).get("trials_in_cover")
    if not tc or tc["first_left"] is None:
        return ""
    k = tc["covered_trials"]
    return (f"; the learning law's plant condition is proven over its trial's cover, which "
            f"{tc['method']}'s trial {tc['first_left']} of {tc['trials']} left: the proof covers "
            + ("none of its trials" if k == 0 else f"its trials 1..{k}") + " only")


def _cover_message(sim: SimulationResult) -> str:
    """The simulation stage's words on the plant condition's cover ("" without a check)."""
    cc = sim.cover_check
    if cc is None:
        return ""
    if cc.first_left is None:
        return "; every trial in the plant condition's cover"
    return (f"; trial {cc.first_left} left the plant condition's cover (the proof covers "
            + ("no trial" if cc.covered_trials == 0 else f"trials 1..{cc.covered_trials}")
            + ")")


def _describe_design(ref: ReferenceDesign, note: str = "") -> str:
    s = ref.solver
    if ref.method == "rest_to_rest":
        return "the [joint_path] of the problem file, as given"
    if note:
        return (f"{ref.placement} placement, inverse kinematics at the knots, interpolated "
                f"(no design NLP: {note})")
    if s is None:
        return f"{ref.placement} placement, interpolated without the design NLP"
    obj = "" if ref.objective is None else f", objective {ref.objective.total:.4g}"
    return f"{s.status}, {s.iterations} iterations, IPOPT {s.wall_s:.2f} s{obj}"


def _compare_placements(
    spec: ProblemSpec, method: str, used: ReferenceDesign, wall_s: float
) -> dict[str, PlacementOutcome]:
    """The design of ``method`` with every placement, one solve per placement: the optimized
    design starts from (and returns, in ``starts``) the fixed placements, the one in use
    among them."""

    def outcome(ref: ReferenceDesign, wall: float) -> PlacementOutcome:
        if ref.solver is not None and not ref.solver.success:
            return PlacementOutcome(
                placement=ref.placement, objective=None, solver=ref.solver,
                error=" ".join(f"IPOPT returned {ref.solver.status}; {ref.solver.message}".split()),
                wall_s=wall,
            )
        return PlacementOutcome(
            placement=ref.placement, objective=ref.objective, solver=ref.solver, wall_s=wall
        )

    out = {used.placement: outcome(used, wall_s)}
    designs = list(used.starts)
    if method == "rational":
        designs += [
            design_reference(spec, method, placement=p, solve=False)
            for p in ("uniform", "nonuniform") if p != used.placement
        ]
    elif used.placement != "optimized":
        opt = design_reference(
            spec, method, placement="optimized", raise_on_failure=False, reuse=(used,)
        )
        designs += [opt, *opt.starts]
    for ref in designs:
        if ref.placement not in out:
            out[ref.placement] = outcome(ref, ref.wall_s)
    return {p: out[p] for p in PLACEMENTS if p in out}


def design(
    spec: ProblemSpec,
    *,
    methods: Sequence[str] | None = None,
    placement: str | None = None,
    iterations: int | None = None,
    codegen: bool = True,
    compare_placements: bool = False,
    progress: Callable[[StageEvent], None] | None = None,
    scope: str = "plant",
    robustness: bool = False,
    laws: Sequence[str] | None = None,
    worker: Worker | None = None,
    while_certifying: Callable[[DesignResult], object] | None = None,
    heartbeat_s: float | None = HEARTBEAT_S,
) -> DesignResult:
    """Run the whole design of a problem: references, trials, certificate and C package.

    For each spline method: the reference design NLP (:func:`rcopt.trajectory.design_reference`),
    its jerk metrics (:func:`rcopt.splines.trajectory_metrics`) and the repetitive controller's
    trials on the true plant (:func:`rcopt.simulation.simulate`); then, once, the stability
    certificate (:func:`rcopt.certificate.certify_problem`) and optionally the C package.

    Parameters
    ----------
    spec : ProblemSpec
        The problem (:func:`rcopt.problem.load_problem`).
    methods : sequence of str, optional
        Spline methods, default ``[trajectory].methods`` (painting: cubic, improved, quintic).
        ``"rational"`` is interpolated without the NLP (``solve=False``). Ignored for a
        ``[joint_path]`` problem, whose reference is given (method ``"rest_to_rest"``).
    placement : {"uniform", "nonuniform", "optimized"}, optional
        Control-point placement, default ``[trajectory].placement``.
    iterations : int, optional
        Trials per method, default ``[ilc].iterations``.
    codegen : bool
        Generate the C package (:func:`rcopt.codegen.build_package`) of the best method's
        reference, with the learning input of its last trial compiled in (taken from its
        trials, not simulated again), then build its example and check it against Python
        (:func:`rcopt.codegen.check_example`), as ``rcopt codegen`` does. A failure, or no C
        compiler, is recorded in :attr:`DesignResult.codegen` (:class:`CodegenOutcome`), not
        raised.
    compare_placements : bool
        Also design every method with the other placements and keep their objective terms and
        IPOPT reports in :attr:`MethodResult.placements` (costs one more NLP per placement).
    progress : callable, optional
        Called with a :class:`StageEvent` when a stage starts and ends.
    scope : {"plant", "nominal", "set"}
        What the certificate covers (:func:`rcopt.certificate.certify_problem`).
    robustness : bool
        Also compute the learning law's robustness margins (about 1.5 s; ``rcopt design`` does);
        not for a Q-filter or delta >= 2 design, whose margins need the lifted bound (minutes:
        ``rcopt verify --robustness``); the report says so.
    laws : sequence of str, optional
        Also run these learning laws on the best method's trials and compare them
        (:func:`rcopt.law_comparison.compare_laws`, :attr:`DesignResult.laws`); the run of
        ``[ilc].law`` is the method's own.
    worker : rcopt._background.Worker, optional
        A background process for the stability stage (``rcopt design`` passes one): the
        certificate is computed there, beside the references, trials and C package of the
        main process, and is the same as without a worker (its arguments and value are
        pickled). It starts once the best method is known (the certificate reads its trial:
        the horizon, the reference's peaks for the plant's gain LMI, the torque for a limit),
        beside the codegen stage and the report's figures; for ``scope="nominal"`` without
        ``[design].free_duration`` and ``[controller].torque_limit``, and for a URDF arm
        with the ``"pd"`` law and no lifted bound on a designed duration (whose certificate
        then reads no trial of a method), it starts before the first reference. The
        stage's ``elapsed_s`` is then its own wall time in the worker, so the stages' times
        add up to more than ``timings_s["total"]``; its message says so.
    while_certifying : callable, optional
        With a ``worker``: called once every other stage is done, while the certificate may
        still be computed, with the result so far: a :class:`DesignResult` whose
        ``stability`` is None and whose ``stability_note`` says it is being computed
        (``rcopt design`` draws the report's figures then). Not called without a worker.
    heartbeat_s : float or None
        During a reference design NLP's IPOPT solve longer than this, one progress line on
        stderr every ``heartbeat_s`` seconds (:func:`rcopt.trajectory.design_reference`);
        None: silent (``rcopt design --quiet``).

    Returns
    -------
    DesignResult

    Raises
    ------
    InputError
        A bad option, or a waypoint the arm cannot reach.
    SolverError
        A reference design IPOPT cannot solve; the message names the limit that cannot be met.

    Notes
    -----
    A learning iteration that diverges is a result, not an error: the method's trials stop at
    the diverging trial, :attr:`MethodResult.diverged_at` is set and the verdict says so.

    A URDF arm runs every stage too. Its reference is the design NLP's; where IPOPT stops
    without a solution for a numerical reason (:data:`URDF_FALLBACK_STATUSES`) it is inverse
    kinematics at the knots, interpolated (:attr:`MethodResult.reference_note` says why; the
    stage line and the verdict say so), and an input error or a proven infeasible problem is
    raised as for a planar arm. Its certificate is :func:`rcopt.certificate.certify_urdf`'s over
    the task's joint box (:func:`rcopt.box_certificate.task_joint_box`), the scoped verdict
    of ``rcopt verify``, not certified where a reference or a trial leaves that box; where the
    certificate refuses the file, :attr:`DesignResult.stability` is None,
    :attr:`DesignResult.stability_note` gives the reason, the stage reports "not certified:
    <reason>" and the design is not a success.

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> spec = load_problem(problems_dir() / "painting.toml")
    >>> res = design(spec, methods=["rational"], iterations=2, codegen=False)
    >>> m = res.methods["rational"]
    >>> m.simulation.n_trials, m.rms_falling, res.certified
    (2, True, True)
    """
    t_total = time.perf_counter()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    spec, _ = resolve_q_filter(spec)  # [ilc].q_filter_cutoff_hz = "design": once, here
    placement = spec.trajectory.placement if placement is None else placement
    check_choice("placement", placement, PLACEMENTS)
    chosen = _check_methods(spec, methods, placement)
    n_trials = spec.ilc.iterations if iterations is None else int(
        check_scalar("iterations", iterations, integer=True, positive=True)
    )
    run_codegen = bool(codegen)

    def emit(stage: str, method: str | None, state: str, elapsed: float | None = None,
             message: str = "") -> None:
        if progress is not None:
            progress(StageEvent(stage=stage, method=method, state=state, elapsed_s=elapsed,
                                message=message))

    timings: dict[str, float] = dict.fromkeys(STAGES, 0.0)

    emit("model", None, "start")
    t0 = time.perf_counter()
    arm = model_arm(spec)
    timings["model"] = time.perf_counter() - t0
    kind = f"joint arm from {spec.robot.urdf}" if spec.robot.is_urdf else "link planar arm"
    emit("model", None, "done", timings["model"], f"{spec.n_joints}-{kind}")

    background: Task | None = None  # the stability stage in the worker process
    t_background = 0.0

    def certify_beside(setup: TrialSetup | None) -> None:
        nonlocal background, t_background
        emit("stability", None, "start")
        t_background = time.perf_counter()
        background = worker.submit(_certify_timed, spec, setup, scope, robustness)

    early = (worker is not None and worker.alive
             and not _certificate_reads_the_reference(spec, scope))
    if early:
        certify_beside(None)
    elif worker is not None and worker.alive and not spec.robot.is_urdf:
        # the certificate's parts that read no trial, in the worker while the references run
        worker.submit(prepare_certificate, spec, scope=scope)

    results: dict[str, MethodResult] = {}
    setups: dict[str, TrialSetup] = {}  # one trial setup per method, shared by its stages
    for method in chosen:
        stage_s: dict[str, float] = {}
        emit("reference", method, "start")
        t0 = time.perf_counter()
        ref, note = _design_reference(spec, method, placement, heartbeat_s)
        stage_s["reference"] = time.perf_counter() - t0
        emit("reference", method, "done", stage_s["reference"], _describe_design(ref, note))
        placements: dict[str, PlacementOutcome] = {}
        if compare_placements and note:  # no design NLP for this arm: nothing to compare
            emit("reference", method, "skipped", message="placements not compared: the "
                 "reference is inverse kinematics at the knots, without the design NLP")
        elif compare_placements and spec.path is not None:
            t0 = time.perf_counter()
            placements = _compare_placements(spec, method, ref, stage_s["reference"])
            stage_s["reference"] += time.perf_counter() - t0
            emit("reference", method, "done", time.perf_counter() - t0, "placements: " + ", ".join(
                f"{p} {o.objective.total:.4g}" if o.objective else f"{p} failed"
                for p, o in placements.items()))

        emit("metrics", method, "start")
        t0 = time.perf_counter()
        tm = trajectory_metrics(ref.trajectory) if isinstance(ref.trajectory, Trajectory) else None
        stage_s["metrics"] = time.perf_counter() - t0
        emit("metrics", method, "done", stage_s["metrics"],
             "" if tm is None else f"RMS jerk {np.max(tm.rms_jerk):.4g} rad/s^3")

        emit("simulation", method, "start")
        t0 = time.perf_counter()
        diverged_at, why = None, None
        try:
            # a reference whose duration was a design variable runs over its own duration
            free = spec.path is not None and spec.design.free_duration
            setups[ref.method] = trial_setup(spec, ref.trajectory,
                                             ref.duration_s if free else None)
            sim = simulate(spec, setup=setups[ref.method], iterations=n_trials, progress=False)
        except DivergenceError as err:
            sim = err.result  # type: ignore[attr-defined]
            diverged_at, why = err.trial, " ".join(str(err).split())
        stage_s["simulation"] = time.perf_counter() - t0
        emit("simulation", method, "done", stage_s["simulation"],
             f"RMS {sim.rms_rad[0]:.3g} -> {sim.rms_rad[-1]:.3g} rad over {sim.n_trials} trials"
             + ("" if diverged_at is None else f", DIVERGED at trial {diverged_at}")
             + _cover_message(sim))
        for k, v in stage_s.items():
            timings[k] += v
        results[ref.method] = MethodResult(
            method=ref.method, reference=ref, simulation=sim, metrics=tm,
            converged_ratio=spec.ilc.converged_ratio, diverged_at=diverged_at,
            divergence_message=why, placements=placements,
            timings_s=stage_s, reference_note=note,
        )

    best = _pick_best(results.values())  # the same choice as DesignResult.best_method
    # the certificate's ILC horizon is the best method's trial (with [design].free_duration
    # its designed duration), the horizon of its reported trials and of the C package
    cert_setup = setups[best.method] if best else next(iter(setups.values()), None)
    if (early and cert_setup is not None and cert_setup.duration_s != spec.duration_s
            and (not spec.robot.is_urdf or _urdf_reads_the_horizon(spec))):
        background = None  # not the horizon the early certificate covers: certify again
    if worker is not None and worker.alive and background is None:
        certify_beside(cert_setup)  # beside the law comparison and codegen stage

    comparison = None
    if laws and best is not None:
        emit("laws", best.method, "start", message=", ".join(laws))
        t0 = time.perf_counter()
        comparison = compare_laws(spec, laws, setup=setups[best.method], iterations=n_trials,
                                  method=best.method, reuse={spec.ilc.law: best.simulation})
        timings["simulation"] += time.perf_counter() - t0
        emit("laws", best.method, "done", time.perf_counter() - t0, "; ".join(
            f"{k} {r.simulation.rms_rad[-1]:.3g} rad" for k, r in comparison.runs.items()))

    certified: tuple[StabilityReport | BoxCertificate | None, str] | None = None
    if background is None:
        emit("stability", None, "start")
        t0 = time.perf_counter()
        certified = _certify(spec, setup=cert_setup, scope=scope, robustness=robustness)
        timings["stability"] = time.perf_counter() - t0
        emit("stability", None, "done", timings["stability"], _stability_message(*certified))

    outcome = None
    if run_codegen and best is not None:
        emit("codegen", None, "start")
        outcome = _run_codegen(spec, best, setups[best.method])
        timings["codegen"] = outcome.wall_s
        emit("codegen", None, "done", outcome.wall_s, f"{outcome.status}: {outcome.message}")
    else:
        emit("codegen", None, "skipped", message="off" if not run_codegen else
             "every method diverged")

    if certified is None:
        assert background is not None
        if while_certifying is not None:
            while_certifying(DesignResult(
                spec=spec, arm=arm, placement=placement, iterations=n_trials, methods=results,
                stability=None, codegen=outcome, timings_s=dict(timings), started_utc=started,
                stability_note="the certificate is being computed in a background process",
                laws=comparison, background_stages=("stability",),
            ))
        t0 = time.perf_counter()
        try:
            certified, own_s = background.result()
        except WorkerError:  # the process ended (killed, out of memory): certify here instead
            certified, own_s = _certify_timed(spec, cert_setup, scope, robustness)
        waited = time.perf_counter() - t0
        timings["stability"] = own_s
        # what ran meanwhile: the stages this design has (no codegen with codegen=False)
        beside = ", ".join(
            [*(["the references", "simulations"] if early else []),
             *(["the law comparison"] if comparison is not None else []),
             *(["codegen"] if codegen else [])]) or "the report's figures"
        ahead = getattr(certified[0], "timings_s", {}).get("prepared")  # prepare_certificate
        emit("stability", None, "done", own_s,
             f"{_stability_message(*certified)} (in a background process beside {beside}, "
             f"{time.perf_counter() - t_background:.2f} s after it started; waited "
             f"{waited:.2f} s for it" + ("" if not ahead else
             f"; and {ahead:.2f} s before, its trial-independent LMIs beside the references")
             + ")")
    stab, stab_note = certified
    stab = _stay_in_box(stab, results)
    stab = _trials_in_cover(stab, None if best is None else results[best.method])
    timings["total"] = time.perf_counter() - t_total
    return DesignResult(
        spec=spec, arm=arm, placement=placement, iterations=n_trials, methods=results,
        stability=stab, codegen=outcome, timings_s=timings, started_utc=started,
        stability_note=stab_note,
        laws=comparison,
        background_stages=() if background is None else ("stability",),
    )
