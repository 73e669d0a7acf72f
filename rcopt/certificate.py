"""The certificate of a problem file, and its outputs: certificate.json, stability.md, a figure.

:func:`certify_problem` answers both stability questions for a
:class:`~rcopt.problem.ProblemSpec` and a scope (:data:`SCOPES`): the plant of the file (the
default), the nominal model, or every plant of ``[uncertainty]``. It computes the LMI
certificates of the nominal feedback loop with the disturbance observer (:mod:`rcopt.stability`,
formulation.md §2) and the nominal lifted convergence of the learning law
(:mod:`rcopt.ilc_convergence`, formulation.md §3); for the plant and the set also the proven
learning bound of the mismatched sampled-data loop (:mod:`rcopt.plant_ilc`) and the plant's
decay-rate LMI (:mod:`rcopt.plant_lmi`). It returns a :class:`StabilityReport`, which says what
it covers (:attr:`StabilityReport.scope`), part by part (:attr:`StabilityReport.coverage`; the
verdict line names every part that covers less than the scope), and what it leaves out (its
caveats, for example a torque limit the reference reaches: the certificate then covers the
unsaturated loop only).

The outputs are made here and nowhere else:

* :func:`certificate_dict` is the one serialiser of a :class:`StabilityReport`: it is
  ``certificate.json`` and the ``stability`` section of a design's ``metrics.json``. Joints are
  numbered 1..n (as ``rcopt verify`` prints them) and numbers that are not finite are ``null``
  (docs/stability.md documents the layout, docs/metrics.schema.json validates it);
* :func:`render_markdown` is ``stability.md``; :func:`plot_ilc_condition` renders the
  frequency-domain condition as PNG bytes;
* :func:`verification_files` gives the three files as bytes and :func:`write_verification`
  writes them into a folder, atomically.

certificate.json carries the robot, plant and set parameters it was computed for
(``parameters``), so that the numpy re-check of docs/stability.md rebuilds M(q) from them.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from rcopt._json import json_ready
from rcopt._output import atomic_output_dir, check_output_dir
from rcopt.errors import InputError, ProblemFileError
from rcopt.ilc_convergence import IlcAnalysis, IlcAnalysisSettings, ilc_convergence
from rcopt.plant_ilc import PlantIlcAnalysis
from rcopt.plant_lmi import PlantDecayCertificate, PlantGainCertificate, PlantGainProgram
from rcopt.plant_margins import RobustnessMargins
from rcopt.stability import (
    ErrorSystem,
    LmiCertificate,
    LmiSettings,
    certify_decay,
    certify_gain,
    error_system,
)

if TYPE_CHECKING:  # pragma: no cover
    from rcopt._verify_figure import FigureWorker
    from rcopt.box_certificate import BoxCertificate, JointBox
    from rcopt.problem import ProblemSpec
    from rcopt.set_gain_lmi import SetGainCertificate
    from rcopt.set_lmi import SetDecayCertificate
    from rcopt.trial import TrialSetup

__all__ = [
    "StabilityReport",
    "stability_report",
    "certify_problem",
    "prepare_certificate",
    "certify_urdf",
    "lmi_settings_of",
    "certificate_dict",
    "render_markdown",
    "plot_ilc_condition",
    "verification_files",
    "write_verification",
    "check_verification_out",
    "CERTIFICATE_VERSION",
    "SCOPES",
    "SCOPE_NAMES",
    "NOMINAL_SCOPE",
    "PLANT_SCOPE",
    "SET_SCOPE",
    "SATURATION_CAVEAT",
    "LEARNING_MARGIN",
    "LEARNING_ACCURACY",
]

#: Version of the certificate.json layout documented in docs/stability.md (2: joints numbered
#: from 1, non-finite numbers as null, ``scope``, ``caveats`` and ``settings``; 3: the requested
#: ``scope_key``, ``coverage`` (what each part covers), ``plant`` (the plant learning analysis
#: and decay LMI), ``parameters`` (robot, plant and set the certificate was computed for),
#: ``saturation`` and ``robustness``).
CERTIFICATE_VERSION = 3

#: Scopes :func:`certify_problem` accepts: the plant of the file (the default), the nominal
#: model, every plant of ``[uncertainty]``.
SCOPES = ("plant", "nominal", "set")

#: What a certificate of the nominal model is about.
NOMINAL_SCOPE = "the nominal model of [robot], not the plant of [plant]"

#: What a certificate of the plant of the file is about.
PLANT_SCOPE = "the plant of the file ([plant]; controller and observer on the model [robot])"

#: What a certificate over the uncertainty set is about.
SET_SCOPE = "every plant of the set [uncertainty] (controller and observer on the model [robot])"

#: Scope key -> the words every output uses.
SCOPE_NAMES = {"plant": PLANT_SCOPE, "nominal": NOMINAL_SCOPE, "set": SET_SCOPE}

#: The learning law of the plant (or the set) is certified only if the proven bound of its
#: symbol is below ``1 - LEARNING_MARGIN``; the bound is computed to ``LEARNING_ACCURACY``
#: (upper minus an attained value), which the margin must exceed.
LEARNING_MARGIN = 1e-3

#: Accuracy of the proven bound of the plant's learning symbol (see :data:`LEARNING_MARGIN`).
LEARNING_ACCURACY = 1e-4

#: Grid step of the plant decay LMI, degrees (its between-grid bound is cruder than the
#: nominal cover's, so it needs a finer grid than ``[verify].grid_step_deg``).
PLANT_GRID_STEP_DEG = 2.0

#: Relative tolerance of the plant decay rate's bisection (verify's time budget: each solve
#: costs about half a second on the 2-degree grid).
PLANT_DECAY_TOLERANCE = 0.25

#: Grid step over theta2 in [0, pi] of the plant's gain LMI
#: (:func:`rcopt.plant_lmi.plant_gain_system`).
PLANT_GAIN_GRID_STEP_DEG = 1.0

#: What the plant's gain LMI takes as bounded inputs (its coverage in the verdict).
PLANT_GAIN_INPUTS = "bounded friction, disturbance, base motion and model error"

#: The words a certificate of a problem with a torque limit carries.
SATURATION_CAVEAT = "covers the unsaturated loop only"

#: File name of the figure in the verification folder.
FIGURE = "ilc_condition.png"

#: Threads the independent parts of a certificate run in (the three nominal LMIs, the plant's
#: decay and gain LMIs); Clarabel releases the GIL while it solves, so on a machine with more
#: than one core they overlap with each other and with the main thread's work (the learning
#: analyses, the figure). 1 runs them one after the other. Each part is the same computation
#: either way, so the certificate is the same, bit for bit.
MAX_THREADS = 4

_T = TypeVar("_T")


class _Beside:
    """Independent parts of a certificate, each in a thread of its own (a context manager).

    :meth:`start` starts one; the function it returns waits for it and gives its value and
    its own wall time (which overlaps the others'), or raises what it raised. Leaving the
    ``with`` block waits for every part (and cancels those not started after an exception).
    """

    def __init__(self, max_threads: int | None = None, *, record: bool = False) -> None:
        n = MAX_THREADS if max_threads is None else max_threads
        self._pool = (ThreadPoolExecutor(n, thread_name_prefix="rcopt-certificate")
                      if n > 1 else None)
        self._record = record
        self.started: dict[str, Future[Any]] = {}
        """With ``record``: each part started, by :func:`_part_key`."""
        self.prepared_s = 0.0
        """Own wall time of the parts taken from :func:`prepare_certificate`, s."""

    def __enter__(self) -> _Beside:
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=exc_type is not None)

    def start(self, fn: Callable[..., _T], *args: Any, **kwargs: Any
              ) -> Callable[[], tuple[_T, float]]:
        """Start ``fn(*args, **kwargs)``; return the function that waits for it.

        A part :func:`prepare_certificate` computed in this process for the same arguments is
        taken from there (once) instead.
        """
        key = _part_key(fn, args, kwargs) if _PREPARED or self._record else ""
        if key in _PREPARED:
            prepared = _PREPARED.pop(key)
            if prepared.exception() is None:
                self.prepared_s += prepared.result()[1]
            return prepared.result

        def timed() -> tuple[_T, float]:
            t = time.perf_counter()
            value = fn(*args, **kwargs)
            return value, time.perf_counter() - t

        if self._pool is None:  # one after the other: now
            future: Future[tuple[_T, float]] = Future()
            try:
                future.set_result(timed())
            except Exception as err:  # kept for result(), as a thread's would be
                future.set_exception(err)
        else:
            future = self._pool.submit(timed)
        if self._record:
            self.started[key] = future
        return future.result


#: The parts :func:`prepare_certificate` computed in this process: key -> the finished part.
_PREPARED: dict[str, Future[Any]] = {}


def _part_key(fn: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]) -> str:
    """The content of a call: its function and a SHA-256 of its pickled arguments."""
    import hashlib
    import pickle

    data = pickle.dumps((args, sorted(kwargs.items())), protocol=pickle.HIGHEST_PROTOCOL)
    return f"{fn.__module__}.{fn.__qualname__}:{hashlib.sha256(data).hexdigest()}"


# ============================================================================================
# The report
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class StabilityReport:
    """Everything :func:`certify_problem` (or :func:`stability_report`) found.

    Attributes
    ----------
    task : str
        Name of the task (or ``''``).
    system : ErrorSystem
        The augmented error system and its configuration grid.
    decay : LmiCertificate
        Largest certified decay rate (full P).
    gain_block : LmiCertificate
        ISS gain with ``P = blkdiag(P1, P2)`` (Eq. 21 in [1]).
    gain_full : LmiCertificate
        ISS gain with a full P, for comparison.
    ilc : IlcAnalysis
        Lifted ILC convergence.
    certified : bool
        Certified for the scope asked for. Nominal scope: all three LMIs certified and the
        learning law monotonically convergent (``||Q (I - S_Delta H)||_2 < 1``; an only
        asymptotically convergent law, rho < 1 <= norm, is reported but not certified). Plant
        and set: the learning law proven monotone for the plant (set) with the margin, the plant
        decay LMI certified and both nominal gain LMIs certified.
    reasons : tuple of str
        What is not certified, one line each (empty when ``certified``).
    scope : str
        What the certificate is about, in words (:data:`SCOPE_NAMES`).
    caveats : tuple of str
        What the scope leaves out although the problem has it (a torque limit, ...), one line
        each; they do not change ``certified``.
    settings : LmiSettings
        The settings of the LMIs (the ILC analysis' are ``ilc.settings``).
    timings_s : dict
        Wall time of each part, s.
    scope_key : str
        The scope asked for, one of :data:`SCOPES` (``scope`` is its words).
    coverage : tuple of (str, str)
        ``(part, what it covers)`` for each part of the certificate; a part whose cover is
        narrower than ``scope`` starts with "only" (``"ISS-gain LMIs", "only for the nominal
        model (input tau_d_dot)"``), and the verdict line names it.
    plant_ilc : PlantIlcAnalysis or None
        Learning for the plant of the file or the set (None for the nominal scope).
    plant_decay : PlantDecayCertificate or None
        Decay-rate LMI of the plant of the file (None for the nominal scope, or with the reason
        in ``reasons`` when the loop is not covered).
    plant_gain : PlantGainCertificate or None
        The plant's gain LMI with friction, disturbance, base motion and model error as bounded
        inputs: a decay rate and a proven peak bound of the first trial's tracking error (None
        for the nominal scope or when not covered).
    set_decay : SetDecayCertificate or None
        Decay-rate LMI over the masses, inertias and payload of ``[uncertainty]``, by sub-boxes
        (:func:`rcopt.set_lmi.certify_set_decay`; scope ``"set"`` only).
    set_gain : SetGainCertificate or None
        The gain LMI and first-trial error bound for every plant of those masses, inertias and
        payload, with friction, disturbance and base motion at the largest of their
        ``[uncertainty]`` ranges (:func:`rcopt.set_gain_lmi.certify_set_gain`; scope ``"set"``
        only).
    robustness : RobustnessMargins or None
        Largest uniform mass error and payload with monotone learning, when asked for.
    parameters : dict
        The robot, plant and ``[uncertainty]`` parameters the certificate was computed for
        (certificate.json carries them, so M(q) can be rebuilt from the file alone).
    saturation : dict
        The torque limit against the computed torque along the reference, or empty without a
        torque limit.
    margins : dict
        The margins the verdict uses (learning: margin and accuracy of the proven bound) and the
        observer's distance to the integrator's stability limit.
    """

    task: str
    system: ErrorSystem = field(repr=False)
    decay: LmiCertificate
    gain_block: LmiCertificate
    gain_full: LmiCertificate
    ilc: IlcAnalysis
    certified: bool
    reasons: tuple[str, ...]
    scope: str
    caveats: tuple[str, ...] = ()
    settings: LmiSettings = field(default=LmiSettings(), repr=False)
    timings_s: dict[str, float] = field(default_factory=dict)
    scope_key: str = "nominal"
    coverage: tuple[tuple[str, str], ...] = ()
    plant_ilc: PlantIlcAnalysis | None = field(default=None, repr=False)
    plant_decay: PlantDecayCertificate | None = field(default=None, repr=False)
    plant_gain: PlantGainCertificate | None = field(default=None, repr=False)
    set_decay: SetDecayCertificate | None = field(default=None, repr=False)
    set_gain: SetGainCertificate | None = field(default=None, repr=False)
    robustness: RobustnessMargins | None = field(default=None, repr=False)
    parameters: dict[str, Any] = field(default_factory=dict, repr=False)
    saturation: dict[str, Any] = field(default_factory=dict, repr=False)
    margins: dict[str, Any] = field(default_factory=dict, repr=False)
    law: dict[str, Any] | None = field(default=None, repr=False)
    """The learning law that runs when it is not the PD law (:func:`_law_part`): its name,
    each condition of :mod:`rcopt.learning.analysis` with value, limit, margin, status and
    scope, and whether it is certified for :attr:`scope`; None for the PD law, whose
    analysis is :attr:`ilc` and :attr:`plant_ilc`."""
    figure: tuple[IlcAnalysis, bytes] | None = field(default=None, repr=False, compare=False)
    """``(ilc, png)``: :func:`plot_ilc_condition` of ``ilc``, drawn while the LMIs were being
    solved (``certify_problem(figure=True)``); :func:`verification_files` uses it when
    ``ilc`` is :attr:`ilc`, else draws the figure. None: not drawn yet."""

    @property
    def partial(self) -> bool:
        """Some part of the certificate covers less than :attr:`scope` (see :attr:`coverage`)."""
        return any(covers.startswith("only ") for _, covers in self.coverage)

    def verdict_line(self) -> str:
        """``CERTIFIED for <scope>`` (or NOT CERTIFIED), with what each part covers if partial.

        "CERTIFIED" is never written without its scope (house rule 11).
        """
        head = f"{'CERTIFIED' if self.certified else 'NOT CERTIFIED'} for {self.scope}"
        narrower = [f"the {p} {c}" for p, c in self.coverage if c.startswith("only ")]
        return "; ".join([head, *narrower])

    def plant_rows(self) -> list[list[str]]:
        """Rows ``[check, certified, numbers, detail]`` of the plant (or set) parts and the
        robustness, for the design report's stability table (empty for the nominal scope)."""
        rows: list[list[str]] = []
        pi, pd, rb = self.plant_ilc, self.plant_decay, self.robustness
        if pi is not None:
            b = pi.bound
            rows.append([
                f"learning, {pi.scope}", "yes" if pi.certified else "no",
                "-" if b is None else f"sup |g| <= {b.upper:.5f} (margin {pi.margin:g}, "
                f"accuracy {pi.accuracy:g})"
                + ("" if pi.lifted is None or not pi.lifted.decided else
                   f"; lifted ||Q(I - S H)|| <= {pi.lifted.upper:.5f}"), pi.verdict,
            ])
        if pd is not None:
            rows.append([
                "decay rate, plant of the file", "yes" if pd.certified else "no",
                f"alpha = {pd.alpha:.4g} 1/s (abscissa {pd.abscissa:.4g})", pd.reason,
            ])
        sd = self.set_decay
        if sd is not None:
            rows.append([
                "decay rate, uncertainty set", "yes" if sd.certified else "no",
                f"alpha = {sd.alpha:.4g} 1/s ({sd.n_boxes} sub-boxes)", sd.reason,
            ])
        sg = self.set_gain
        if sg is not None:
            g = sg.gain
            rows.append([
                "gain LMI, uncertainty set", "yes" if sg.certified else "no",
                "-" if not sg.certified else
                f"|e| <= {_fmt_vec(g.error_bound)} rad (inputs <= {_fmt_vec(g.input_bound)} "
                f"N m, alpha = {g.alpha:.4g} 1/s)", sg.reason or "first trial, unsaturated",
            ])
        pg = self.plant_gain
        if pg is not None:
            rows.append([
                "gain LMI, plant of the file", "yes" if pg.certified else "no",
                "-" if not pg.certified else
                f"|e| <= {_fmt_vec(pg.error_bound)} rad (inputs <= {_fmt_vec(pg.input_bound)} "
                f"N m, alpha = {pg.alpha:.4g} 1/s)", pg.reason or "first trial, unsaturated",
            ])
        if rb is not None:
            rows.append([
                "robustness of learning", "-",
                f"uniform mass/inertia error <= {100 * rb.uniform_scale_error.certified_at:.1f} "
                f"%, payload <= {rb.payload_kg.certified_at:.3g} kg",
                "monotone learning proven for every plant within these",
            ])
        if self.margins.get("robustness_not_computed"):
            rows.append(["robustness of learning", "-", "-",
                         self.margins["robustness_not_computed"]])
        om = self.margins.get("observer_integrator")
        if om:
            rows.append(["observer vs integrator", "-", f"K h = {om['gain_times_h']:.4g}",
                         om["text"]])
        if self.saturation:
            rows.append(["torque limit", "-",
                         f"{100 * float(np.max(self.saturation['ratio'])):.1f} % of the limit",
                         self.saturation["text"]])
        return rows

    def law_rows(self) -> list[list[str]]:
        """Rows ``[check, certified, numbers, detail]`` of the learning law that runs when it
        is not the PD law (:attr:`law`, :func:`with_learning_law`): one per condition, and,
        after ``rcopt design``, whether its simulated trials stayed in the cover its plant
        condition is proven over (the trials 1..k the proof covers). Empty for the PD law."""
        lw = self.law
        if lw is None or lw.get("name") == "pd":
            return []
        rows: list[list[str]] = []
        for c in lw["conditions"]:
            value, limit = c.get("value"), c.get("limit")
            numbers = ("-" if value is None else f"{value:.6g}"
                       + ("" if limit is None else f" vs limit {limit:.6g}"))
            verdict = ("not analysed" if c["status"] == "not analysed"
                       else ("holds" if c["holds"] else "FAILS") + f" ({c['status']})")
            rows.append([f"learning law {lw['name']}, {c['scope']}",
                         "yes" if c["holds"] and c["status"] == "proven" else "no", numbers,
                         f"{c['condition']}: {verdict}: {c.get('reason', '')}"])
        ft = lw.get("finite_trial")
        if ft:
            rows.append([f"learning law {lw['name']}, finite trial (estimated)", "no",
                         "-" if ft.get("value") is None else
                         f">= {ft['value']:.9g} vs limit {ft['limit']:g}", ft["text"]])
        tc = lw.get("trials_in_cover")
        if tc:
            n, k = tc["trials"], tc["covered_trials"]
            rows.append([f"learning law {lw['name']}, trials in its plant condition's cover",
                         "-", f"all {n} trials" if k == n else f"trials 1..{k} of {n}"
                         if k else f"none of {n} trials", f"{tc['method']}: {tc['text']}"])
        return rows

    def summary(self) -> str:
        """Lines for the terminal: each certificate, the learning law of every joint, caveats."""

        def line(label: str, cert: LmiCertificate, value: str) -> str:
            return f"  {label:<30} {value if cert.certified else 'NOT CERTIFIED: ' + cert.reason}"

        nominal = self.scope_key != "nominal"
        tag = " [nominal]" if nominal else ""
        lines = [f"stability of {self.task or 'design'} ({self.scope}):"]
        pd = self.plant_decay
        if pd is not None:
            lines.append(
                f"  {'decay rate, plant of the file':<30} "
                + (f"alpha = {_fmt(pd.alpha)} 1/s (spectral abscissa {pd.abscissa:.4g} 1/s)"
                   if pd.certified else f"NOT CERTIFIED: {pd.reason}")
            )
        sd = self.set_decay
        if sd is not None:
            lines.append(
                f"  {'decay rate, uncertainty set':<30} "
                + (f"alpha = {_fmt(sd.alpha)} 1/s for every plant of the masses, inertias and "
                   f"payload of [uncertainty] ({sd.n_boxes} sub-boxes, "
                   + ("one common P)" if sd.common_P else "one P per sub-box)")
                   if sd.certified else f"NOT CERTIFIED: {sd.reason}")
            )
        sg = self.set_gain
        if sg is not None:
            g = sg.gain
            lines.append(
                f"  {'gain, uncertainty set':<30} "
                + (f"|e| <= {_fmt_vec(g.error_bound)} rad, |de| <= "
                   f"{_fmt_vec(g.rate_error_bound)} rad/s in the first trial for every plant of "
                   f"the set (inputs <= {_fmt_vec(g.input_bound)} N m; alpha = "
                   f"{_fmt(g.alpha)} 1/s)" if sg.certified else f"NOT CERTIFIED: {sg.reason}")
            )
        pg = self.plant_gain
        if pg is not None:
            lines.append(
                f"  {'gain, plant of the file':<30} "
                + (f"|e| <= {_fmt_vec(pg.error_bound)} rad, |de| <= "
                   f"{_fmt_vec(pg.rate_error_bound)} rad/s in the first trial (inputs <= "
                   f"{_fmt_vec(pg.input_bound)} N m; alpha = {_fmt(pg.alpha)} 1/s)"
                   if pg.certified else f"NOT CERTIFIED: {pg.reason}")
            )
        lines.append(
            line("decay rate (full P)" + tag, self.decay,
                 f"alpha = {_fmt(self.decay.alpha)} 1/s")
        )
        block = "ISS gain, P = blkdiag(P1, P2)"
        unit = " (from M^-1 tau_d)" if self.system.observer_form == "none" else ""
        if self.gain_block is not self.gain_full:
            lines.append(line(block + tag, self.gain_block,
                              f"gamma = {_fmt(self.gain_block.gamma)}{unit}"))
        lines.append(
            line("ISS gain, full P" + tag, self.gain_full,
                 f"gamma = {_fmt(self.gain_full.gamma)}{unit}")
        )
        ilc = self.ilc
        if not ilc.analysed:
            lines.append(f"  {'ILC (' + ilc.form + ')' + tag:<30} {ilc.verdict}: {ilc.reason}")
        for j in ilc.joints:
            # the per-joint reason states the verdict in words ("monotonic convergence in l2")
            lines.append(f"  {f'ILC ({ilc.form}), joint {j.joint + 1}' + tag:<30} {j.reason}")
        if self.plant_ilc is not None:
            pi = self.plant_ilc
            lines.append(f"  {'ILC, mismatched sampled loop':<30} {pi.verdict}: {pi.reason}")
        if self.law is None and not (all(j.verdict == "monotonic" for j in ilc.joints) and (
                self.plant_ilc is None or self.plant_ilc.certified)):
            from rcopt.learning.q_design import q_filter_hint  # the PD law: what to set

            hint = q_filter_hint(ilc, monotone=False)
            lines += [f"  {'hint':<30} {hint}"] if hint else []
        if self.robustness is not None:
            rb = self.robustness
            lines.append(
                f"  {'robustness of learning':<30} monotone for any uniform mass and inertia "
                f"error up to {100 * rb.uniform_scale_error.certified_at:.1f} % and any tip "
                f"payload up to {rb.payload_kg.certified_at:.3g} kg"
            )
        if self.margins.get("robustness_not_computed"):
            lines.append(f"  {'robustness of learning':<30} "
                         f"{self.margins['robustness_not_computed']}")
        obs = self.margins.get("observer_integrator")
        if obs:
            lines.append(f"  {'observer vs integrator':<30} {obs['text']}")
        sat = self.saturation
        if sat:
            lines.append(f"  {'torque limit':<30} {sat['text']}")
        if self.law is not None:
            lw = self.law
            lines.append(f"  {'learning law that runs':<30} {lw['name']}: "
                         + ("certified" if lw["certified"] else "NOT CERTIFIED")
                         + f" for {self.scope}"
                         + (f": {lw['why']}" if lw.get("why") else "")
                         + " (the ILC lines above are the PD law's, of "
                         "[ilc] kp, kd, Delta_s, and do not decide)")
            for c in lw["conditions"]:
                verdict = ("not analysed" if c["status"] == "not analysed"
                           else ("holds" if c["holds"] else "FAILS") + f" ({c['status']}"
                           + ("" if c["status"] == "proven" or not c["holds"]
                              else ": does not certify") + ")")
                lines.append(f"    {c['scope']}: {c['condition']}: {verdict}: {c['reason']}")
            if lw.get("finite_trial"):  # rcopt verify --finite-trial: beside the symbol
                lines.append(f"    {lw['finite_trial']['text']}")
            lines += [f"    not checked: {t}" for t in lw["not_checked"]]
            tc = lw.get("trials_in_cover")
            if tc:  # rcopt design: the simulated trials against the plant condition's cover
                lines.append(f"    simulated trials ({tc['method']}): {tc['text']}")
        lines += [f"  caveat: {c}" for c in self.caveats]
        lines.append(self.verdict_line())
        return "\n".join(lines)


def _ilc_reasons(ilc: IlcAnalysis) -> list[str]:
    """What keeps the learning law from being certified, one line per distinct reason.

    Joints with the same reason (the same gains) share a line: ``learning law, joints 1, 2:``.
    """
    if not ilc.analysed:
        return [f"learning law: {ilc.reason}"]
    by_reason: dict[str, list[int]] = {}
    for j in ilc.joints:
        if j.verdict == "monotonic":
            continue
        text = j.reason
        if j.verdict == "asymptotic":
            # rho < 1 only bounds the error eventually; with ||Q(I - S H)|| >= 1 it may first
            # grow by orders of magnitude (and trip the simulator's divergence guard), so it is
            # not certified as a working design.
            text += "; only monotonic convergence is certified"
        by_reason.setdefault(text, []).append(j.joint + 1)
    out = []
    for text, joints in by_reason.items():
        which = f"joint {joints[0]}" if len(joints) == 1 else "joints " + ", ".join(
            str(k) for k in joints
        )
        out.append(f"learning law, {which}: {text}")
    return out


def stability_report(
    system: ErrorSystem,
    ilc: IlcAnalysis,
    *,
    task: str = "",
    settings: LmiSettings | None = None,
    scope: str = NOMINAL_SCOPE,
    caveats: tuple[str, ...] = (),
) -> StabilityReport:
    """Solve and verify the three LMIs of ``system`` and combine them with ``ilc``.

    Parameters
    ----------
    system : ErrorSystem
        From :func:`rcopt.stability.error_system`.
    ilc : IlcAnalysis
        From :func:`rcopt.ilc_convergence.ilc_convergence`.
    task : str
        Name shown in the outputs.
    settings : LmiSettings, optional
        Margins, condition cap and solver budget of the LMIs; default ``LmiSettings()``.
    scope : str
        What ``system`` and ``ilc`` describe (default :data:`NOMINAL_SCOPE`).
    caveats : tuple of str
        What the scope leaves out, one line each.

    Returns
    -------
    StabilityReport
    """
    cfg = LmiSettings() if settings is None else settings
    with _Beside() as beside:
        return _start_nominal(system, cfg, beside)(
            ilc, task=task, scope=scope, caveats=caveats)


def _start_nominal(
    system: ErrorSystem, cfg: LmiSettings, beside: _Beside
) -> Callable[..., StabilityReport]:
    """Start the three nominal LMIs beside each other; the function returned waits for them
    and makes :func:`stability_report`'s report (arguments ``ilc``, ``task``, ``scope``,
    ``caveats``)."""
    decay_f = beside.start(certify_decay, system, settings=cfg)
    full_f = beside.start(certify_gain, system, structure="full", settings=cfg)
    # Without observer there is no tau_tilde block: blkdiag(P1, P2) would split [e; edot]
    # and cannot hold (the e block of A^T P + P A is zero), so the block slot is the full P.
    block_f = (None if system.observer_form == "none"
               else beside.start(certify_gain, system, structure="block", settings=cfg))

    def finish(ilc: IlcAnalysis, *, task: str, scope: str,
               caveats: tuple[str, ...]) -> StabilityReport:
        timings: dict[str, float] = {"ilc": ilc.elapsed_s}
        decay, timings["decay_lmi"] = decay_f()
        gain_full, timings["gain_lmi_full"] = full_f()
        gain_block, timings["gain_lmi_block"] = (gain_full, 0.0) if block_f is None else block_f()
        return _nominal_report(system, ilc, decay, gain_full, gain_block, cfg, timings,
                               task=task, scope=scope, caveats=caveats)

    return finish


def _nominal_report(
    system: ErrorSystem, ilc: IlcAnalysis, decay: LmiCertificate, gain_full: LmiCertificate,
    gain_block: LmiCertificate, cfg: LmiSettings, timings: dict[str, float], *, task: str,
    scope: str, caveats: tuple[str, ...],
) -> StabilityReport:
    reasons = [
        f"{label}: {cert.reason}"
        for label, cert in (
            ("decay LMI", decay),
            ("gain LMI, P = blkdiag(P1, P2)", gain_block),
            ("gain LMI, full P", gain_full),
        )
        if not cert.certified and not (label.startswith("gain LMI, P =") and cert is gain_full)
    ]
    reasons += _ilc_reasons(ilc)
    return StabilityReport(
        task=task,
        system=system,
        decay=decay,
        gain_block=gain_block,
        gain_full=gain_full,
        ilc=ilc,
        certified=not reasons,
        reasons=tuple(reasons),
        scope=scope,
        caveats=tuple(caveats),
        settings=cfg,
        timings_s=timings,
    )


# ============================================================================================
# Certifying a problem file
# ============================================================================================


def _theta_range(spec: ProblemSpec) -> tuple[float, float] | None:
    """theta2's range from ``[design.limits]`` (None: all of [-pi, pi]).

    The design NLP keeps the joint points within these limits; a ``[joint_path]`` reference,
    which is not designed, widens the range to its own waypoints.

    Only a range inside [-pi, pi] is used as given; anything reaching beyond it is replaced by
    [-pi, pi], which covers every configuration (M depends on cos theta2 only), so the cover is
    never smaller than the joint's range.
    """
    lim = spec.design.limits
    if lim.position_min_rad is None and lim.position_max_rad is None:
        return None
    lo = -math.pi if lim.position_min_rad is None else float(lim.position_min_rad[1])
    hi = math.pi if lim.position_max_rad is None else float(lim.position_max_rad[1])
    if spec.joint_path is not None:
        # A joint-space reference is not designed within the limits: cover where it goes too
        # (each rest-to-rest move is monotone between its waypoints).
        theta2 = [float(w[1]) for w in spec.joint_path.waypoints_rad]
        lo, hi = min(lo, *theta2), max(hi, *theta2)
    if lo < -math.pi or hi > math.pi or not hi > lo:
        return None
    return (lo, hi)


def lmi_settings_of(spec: ProblemSpec) -> LmiSettings:
    """The LMI settings of a problem file: ``[verify]`` over the defaults of :class:`LmiSettings`.

    Parameters
    ----------
    spec : ProblemSpec
        From :func:`rcopt.problem.load_problem`.

    Returns
    -------
    LmiSettings

    Raises
    ------
    ProblemFileError
        If ``[verify].max_condition`` is below 1 (no ``P`` can then satisfy
        ``I <= P <= max_condition I``).
    """
    v = spec.verify
    if v.max_condition < 1:
        raise ProblemFileError(
            f"{spec.source}: [verify].max_condition = {v.max_condition!r}; expected a number "
            ">= 1 (the decay LMI bounds I <= P <= max_condition I)."
        )
    return LmiSettings(
        grid_step_deg=v.grid_step_deg,
        decay_margin=v.decay_margin,
        gain_margin=v.gain_margin,
        max_condition=v.max_condition,
    )


def _reference_samples(
    spec: ProblemSpec, setup: TrialSetup | None = None
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], str]:
    """``(q_r, dq_r, ddq_r)`` (each (n, K)) of the trial's reference, and where it comes from.

    The trial's (``setup``: the designed reference in ``rcopt design``) or else
    :func:`rcopt.trajectory.reference_for` (the quick reference: no design NLP), sampled at
    ``[simulation].sample_time_s``.
    """
    if setup is not None:
        X = (setup.q_r.T, setup.dq_r.T, setup.ddq_r.T)
        return X, "the trial's reference (rcopt.trial.TrialSetup), at the samples"
    from rcopt.trajectory import reference_for

    ref = reference_for(spec)
    h = spec.simulation.sample_time_s
    t = np.arange(int(math.floor(spec.duration_s / h + 1e-9)) + 1) * h
    X = tuple(np.asarray(ref(t, nu), dtype=float).T for nu in (0, 1, 2))
    return X, "rcopt.trajectory.reference_for (no design NLP), sampled at h"  # type: ignore[return-value]


def _saturation(spec: ProblemSpec, setup: TrialSetup | None = None) -> dict[str, Any]:
    """The torque limit against the torque the reference needs.

    The torque the plant needs along the reference, once learning has converged, is its inverse
    dynamics ``M_p(q_r) ddq_r + C_p dq_r + g_p + f_p(dq_r)`` plus the repeating disturbance
    (bounded by ``|offset| + |amplitude|``); the computed torque of the model is reported
    beside it. The reference is the trial's (``setup``: the designed reference in
    ``rcopt design``) or else :func:`rcopt.trajectory.reference_for` (the quick reference: no
    design NLP), sampled at ``[simulation].sample_time_s``. Base motion and the feedback's
    transient torque are not included.
    """
    limit = spec.controller.torque_limit
    if limit is None:
        return {}
    from rcopt.dynamics import arm_from_parameters

    X, which = _reference_samples(spec, setup)
    model = arm_from_parameters(spec.robot.parameters())
    plant = arm_from_parameters(spec.plant.parameters(spec.robot))
    n_t = X[0].shape[1]
    tau_m = np.asarray(model.inverse_dynamics.map(n_t)(*X))
    tau_p = np.asarray(plant.inverse_dynamics.map(n_t)(*X))
    d = spec.plant.disturbance
    dist = (np.zeros(spec.n_joints) if d is None
            else np.abs(np.asarray(d.offset, float)) + np.abs(np.asarray(d.amplitude, float)))
    peak_m = np.max(np.abs(tau_m), axis=1)
    peak_p = np.max(np.abs(tau_p), axis=1) + dist
    lim = np.asarray(limit, dtype=float)
    ratio = peak_p / lim
    reaches = bool(np.any(ratio >= 1.0))
    worst = int(np.argmax(ratio))
    text = (
        f"[controller].torque_limit = {lim.tolist()} N m; the reference needs up to "
        f"{np.round(peak_p, 3).tolist()} N m on the plant (inverse dynamics with friction plus "
        f"the largest disturbance; the model's computed torque: {np.round(peak_m, 3).tolist()}"
        f" N m), {100 * ratio[worst]:.1f} % of the limit of joint {worst + 1}: "
        + ("the design reaches the limit" if reaches else
           "the design stays below the limit (feedback transients and base motion not included)")
    )
    return {
        "torque_limit_Nm": lim, "reference_peak_plant_Nm": peak_p,
        "reference_peak_model_Nm": peak_m, "ratio": ratio, "reaches_limit": reaches,
        "reference": which,
        "text": text,
    }


def _caveats(spec: ProblemSpec, saturation: dict[str, Any]) -> tuple[str, ...]:
    """What the certificate leaves out although the problem file has it.

    The saturation caveat is given only when the design reaches the torque limit (computed
    torque along the reference against ``[controller].torque_limit``, :func:`_saturation`).
    """
    out = []
    if saturation.get("reaches_limit"):
        out.append(
            f"[controller].torque_limit = {saturation['torque_limit_Nm'].tolist()} N m is "
            f"reached along the reference ({100 * float(np.max(saturation['ratio'])):.1f} % of "
            f"the limit): the certificate {SATURATION_CAVEAT}; what happens when the actuators "
            "saturate is not analysed"
        )
    return tuple(out)


def _parameters(spec: ProblemSpec) -> dict[str, Any]:
    """What the certificate was computed for: model, plant and set (for the re-check)."""
    r = spec.robot
    u = spec.uncertainty
    return {
        "robot": {
            "masses_kg": r.masses, "lengths_m": r.lengths, "com_m": r.com or r.lengths,
            "inertias_kg_m2": r.inertias, "gravity_m_s2": r.gravity,
        },
        "plant": {
            "masses_kg": (t := spec.plant.resolved(r))["masses"], "lengths_m": t["lengths"],
            "com_m": t["com"], "inertias_kg_m2": t["inertias"],
        },
        "uncertainty": None if u is None else dataclasses.asdict(u),
        "M_formula": (
            "M(theta2) = M0 + M1 cos(theta2), M0 = [[I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2), "
            "I2 + m2 lc2^2], [I2 + m2 lc2^2, I2 + m2 lc2^2]], M1 = m2 l1 lc2 [[2, 1], [1, 0]] "
            "(formulation.md §1b)"
        ),
        "sample_time_s": spec.simulation.sample_time_s,
    }


#: Why ``rcopt design`` gives no robustness margins for a Q-filter or delta >= 2 design.
ROBUSTNESS_NOT_COMPUTED = (
    "not computed by rcopt design for a Q-filter or delta >= 2 design: each size needs the "
    "finite-horizon lifted bound over a wide rho range (tens of seconds on a quiet 2-core "
    "machine, minutes under load); rcopt verify --robustness "
    "computes them"
)


def _observer_margin(spec: ProblemSpec) -> dict[str, Any]:
    """How far observer A's pole K h is from RK4's real-axis limit (the smallest margin)."""
    from rcopt.problem import rk4_real_axis_limit

    o = spec.observer
    if not o.enabled or o.form != "A":
        return {}
    h = spec.simulation.sample_time_s
    limit = rk4_real_axis_limit()
    kh = max(float(k) for k in o.gain) * h
    return {
        "gain_times_h": kh, "rk4_limit": limit, "factor": limit / kh,
        "text": (f"K h = {kh:.4g} against RK4's limit {limit:.4f}: the observer gain may grow "
                 f"by a factor {limit / kh:.3g} before the integrated observer is unstable"),
    }


def _plant_gain(
    spec: ProblemSpec, setup: TrialSetup | None
) -> tuple[PlantGainCertificate | None, str, float]:
    """The plant's gain LMI with bounded inputs (None and the reason when not covered)."""
    return _solve_plant_gain(_plant_gain_program(spec, setup))


def _plant_gain_program(
    spec: ProblemSpec, setup: TrialSetup | None
) -> tuple[PlantGainProgram | None, str, float]:
    """:func:`_plant_gain` up to its SDP, built and not solved (the Python part)."""
    from rcopt.plant_lmi import plant_gain_program, plant_gain_system, plant_input_bounds

    t = time.perf_counter()
    try:
        gsys = plant_gain_system(spec, grid_step_deg=PLANT_GAIN_GRID_STEP_DEG)
    except InputError as err:
        return None, str(err), time.perf_counter() - t
    X, _ = _reference_samples(spec, setup)
    inputs = plant_input_bounds(spec, np.max(np.abs(X[1]), axis=1),
                                np.max(np.abs(X[2]), axis=1))
    return plant_gain_program(gsys, inputs), "", time.perf_counter() - t


def _solve_plant_gain(
    built: tuple[PlantGainProgram | None, str, float]
) -> tuple[PlantGainCertificate | None, str, float]:
    """:func:`_plant_gain` from :func:`_plant_gain_program`'s result: the solve (Clarabel)."""
    from rcopt.plant_lmi import certify_plant_gain

    program, why, t_build = built
    if program is None:
        return None, why, t_build
    t = time.perf_counter()
    cert = certify_plant_gain(program.system, program.inputs, program=program)
    return cert, "", t_build + time.perf_counter() - t


def _set_gain(spec: ProblemSpec, setup: TrialSetup | None
              ) -> tuple[SetGainCertificate | None, str, float]:
    """The gain LMI over the set (None with the reason when the loop is not covered)."""
    from rcopt.set_gain_lmi import certify_set_gain

    t = time.perf_counter()
    X, _ = _reference_samples(spec, setup)
    try:
        sg = certify_set_gain(spec, np.max(np.abs(X[1]), axis=1), np.max(np.abs(X[2]), axis=1))
    except InputError as err:
        return None, str(err), time.perf_counter() - t
    return sg, "", time.perf_counter() - t


def _plant_learning(
    spec: ProblemSpec, scope: str, setup: TrialSetup | None = None
) -> PlantIlcAnalysis:
    """The plant (or set) learning analysis."""
    from rcopt.plant_ilc import plant_ilc_analysis
    from rcopt.plant_ilc_bound import with_lifted_bound

    pil = plant_ilc_analysis(
        spec,
        scope="uncertainty set" if scope == "set" else "plant of the file",
        margin=LEARNING_MARGIN,
        accuracy=LEARNING_ACCURACY,
    )
    # Q-filter or delta >= 2: the finite-horizon lifted bound decides (docs/plant-certificate.md)
    return with_lifted_bound(spec, pil, duration_s=None if setup is None else setup.duration_s)


def _plant_decay(spec: ProblemSpec) -> tuple[PlantDecayCertificate | None, str]:
    """The plant decay LMI (None and the reason when not covered)."""
    from rcopt.plant_lmi import certify_plant_decay, plant_error_system

    try:
        psys = plant_error_system(spec, grid_step_deg=PLANT_GRID_STEP_DEG)
    except InputError as err:
        return None, str(err)
    return certify_plant_decay(psys, tolerance=PLANT_DECAY_TOLERANCE), ""


def certify_problem(
    spec: ProblemSpec,
    *,
    scope: str = "plant",
    lmi_settings: LmiSettings | None = None,
    ilc_settings: IlcAnalysisSettings | None = None,
    robustness: bool = False,
    robustness_lifted: bool = True,
    setup: TrialSetup | None = None,
    figure: bool | FigureWorker = False,
) -> StabilityReport:
    """Certify a problem file's design for a scope: error-system LMIs and ILC convergence.

    Uses the nominal model ``[robot]``, ``[controller]`` Kp and Kd, ``[observer]``, ``[ilc]``,
    ``[simulation].sample_time_s``, the trial length and ``[verify]``; for the scopes
    ``"plant"`` and ``"set"`` also ``[plant]`` and ``[uncertainty]``. theta2 is covered over
    the ``[design.limits]`` position limits when given, else over ``[-pi, pi]`` (the plant
    decay LMI always over ``[-pi, pi]``).

    What each scope certifies (:attr:`StabilityReport.coverage` says it part by part):

    ``"plant"`` (default)
        learning: the plant of the file, a proven bound of the learning symbol of the sampled
        (RK4, h) mismatched loop (:func:`rcopt.plant_ilc.plant_ilc_analysis`) below
        ``1 - LEARNING_MARGIN``; decay LMI: the plant of the file
        (:func:`rcopt.plant_lmi.certify_plant_decay`); gain LMI: the plant of the file, with
        friction, disturbance, base motion and model error as bounded inputs, and a proven
        bound of the first trial's error (:func:`rcopt.plant_lmi.certify_plant_gain`).
    ``"set"``
        learning: every plant of ``[uncertainty]`` (proven, exact rho range); decay LMI: every
        plant of its masses, inertias and payload (:func:`rcopt.set_lmi.certify_set_decay`,
        exact polytopes of W per theta2 cell; the plant of the file's is reported beside it);
        gain LMI: every plant of those masses, inertias and payload with friction, disturbance
        and base motion at the largest of their ranges
        (:func:`rcopt.set_gain_lmi.certify_set_gain`), and the plant of the file's.
    ``"nominal"``
        everything for the nominal model (the LMIs of :mod:`rcopt.stability` and the lifted
        ILC analysis), the nominal certificate.

    The nominal LMIs and lifted analysis are computed for every scope and reported; for
    ``"plant"`` and ``"set"`` the nominal LMIs and the nominal learning verdict are shown but
    do not decide. A ``[controller].torque_limit`` that the reference reaches adds the caveat
    that the certificate covers the unsaturated loop only.

    Parameters
    ----------
    spec : ProblemSpec
        From :func:`rcopt.problem.load_problem`.
    scope : {"plant", "nominal", "set"}
        What to certify; ``"set"`` needs an ``[uncertainty]`` section.
    lmi_settings : LmiSettings, optional
        Default: ``[verify]`` of the file (:func:`lmi_settings_of`).
    ilc_settings : IlcAnalysisSettings, optional
        Default: ``IlcAnalysisSettings()``.
    robustness : bool
        Also compute :func:`rcopt.plant_margins.robustness_margins` (about 1.5 s): the largest
        uniform mass error and payload for which learning stays monotone.
    robustness_lifted : bool
        With ``robustness``, also compute the margins of a design whose verdict rests on the
        finite-horizon lifted bound (a Q-filter or delta >= 2): each size then needs
        :func:`rcopt.plant_ilc_bound.lifted_plant_bound` over a wide rho range, minutes
        instead of seconds. False (``rcopt design``) skips them and says so in
        ``margins["robustness_not_computed"]``; ``rcopt verify --robustness`` computes them.
    setup : rcopt.trial.TrialSetup, optional
        The trial whose horizon the ILC analysis covers (N = T / h of
        :func:`rcopt.trial.trial_setup`: with ``[design].free_duration`` the designed
        reference's duration, as the simulated trials and the C package); default the file's
        trial duration.
    figure : bool or rcopt._verify_figure.FigureWorker
        Also draw the verification folder's figure (:func:`plot_ilc_condition`) while the
        LMIs are solved (:attr:`StabilityReport.figure`), for a caller that writes the folder
        (``rcopt verify --out``): True in this process, or in the process of
        :func:`rcopt._verify_figure.start_figure_worker` (started by the caller before it
        imports this module; closed here), which draws it with the same function (the same
        bytes; drawn here if the process fails).

    Returns
    -------
    StabilityReport

    Notes
    -----
    The independent parts (the three nominal LMIs, the plant's decay LMI and its gain LMI) run
    in threads beside each other and beside the learning analyses (:data:`MAX_THREADS`);
    each is the computation it is alone, so the report is the same.

    Raises
    ------
    InputError
        If a planar robot does not have two joints (the configuration cover is for two-link
        arms; a URDF arm is certified over its joint box by :func:`certify_urdf`), or
        ``scope`` is not one of :data:`SCOPES`.
    ProblemFileError
        If ``scope = "set"`` and the file has no ``[uncertainty]`` section.

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> spec = load_problem(problems_dir() / "painting.toml")
    >>> report = certify_problem(spec, scope="nominal")
    >>> report.certified, round(report.gain_block.gamma, 4), report.ilc.verdict
    (True, 0.025, 'monotonic')
    >>> dict(certify_problem(spec).coverage)["gain LMI"]
    'plant of the file (bounded friction, disturbance, base motion and model error)'
    """
    from rcopt.problem import require_q_filter_resolved

    require_q_filter_resolved(spec, "rcopt.certificate.certify_problem")
    if scope not in SCOPES:
        raise InputError(f"scope = {scope!r}; expected one of {', '.join(map(repr, SCOPES))}.")
    if scope == "set" and spec.uncertainty is None:
        raise ProblemFileError(
            f"{spec.source}: no [uncertainty] section; the scope 'set' certifies every plant of "
            "that set (ranges of link masses, inertias and a payload, docs/problem-format.md). "
            "Add one, or use --scope plant."
        )
    if spec.n_joints != 2:
        urdf = (" A URDF arm is certified over its joint box by rcopt.certificate.certify_urdf "
                "(rcopt verify)." if spec.robot.is_urdf else "")
        raise InputError(
            f"{spec.source}: [robot] has {spec.n_joints} joints; expected 2: the certified cover "
            "of M^-1(q) is implemented for two-link arms (M depends on theta2 only). "
            "rcopt.ilc_convergence.ilc_convergence analyses the learning law of any arm." + urdf
        )
    if setup is not None and setup.spec is not spec:
        raise InputError(
            f"certify_problem got the setup of {setup.spec.source} for {spec.source}; expected "
            "the setup of the same problem."
        )
    try:
        lmi = lmi_settings_of(spec) if lmi_settings is None else lmi_settings
        t = time.perf_counter()
        system = _nominal_system(spec, lmi)
        t_sys = time.perf_counter() - t
        _import_for_threads()
        with _Beside() as beside:
            return _certify_beside(spec, scope, lmi, system, t_sys, beside,
                                   ilc_settings=ilc_settings, robustness=robustness,
                                   robustness_lifted=robustness_lifted, setup=setup,
                                   figure=figure)
    finally:
        if not isinstance(figure, bool):
            figure.close()


def _import_for_threads() -> None:
    """Import here what the parts import in their threads (Clarabel, scipy.sparse, the quick
    reference): two threads importing modules that import each other can meet in Python's
    import locks and one of them get a partly initialised module."""
    import hashlib  # noqa: F401
    import tempfile  # noqa: F401

    import clarabel  # noqa: F401
    import scipy.sparse  # noqa: F401

    import rcopt._native  # noqa: F401
    import rcopt.trajectory  # noqa: F401


def _nominal_system(spec: ProblemSpec, lmi: LmiSettings) -> ErrorSystem:
    """The nominal error system of a problem on its configuration cover."""
    from rcopt.dynamics import arm_from_parameters

    arm = arm_from_parameters(spec.robot.parameters())
    obs = spec.observer
    return error_system(
        arm,
        spec.controller.Kp,
        spec.controller.Kd,
        observer_form=obs.effective_form,
        observer_gain=obs.gain if obs.enabled else None,
        theta_range_rad=_theta_range(spec),
        grid_step_deg=lmi.grid_step_deg,
    )


def prepare_certificate(spec: ProblemSpec, *, scope: str = "plant") -> float:
    """Compute the parts of ``certify_problem(spec, scope=scope)`` that read no trial, ahead.

    The three nominal LMIs and (scopes ``"plant"`` and ``"set"``) the plant's decay LMI do not
    depend on the reference or the horizon. ``rcopt design`` computes them here, in its
    background process, while the references are designed; the next :func:`certify_problem`
    in the same process takes each part whose inputs are the same, bit for bit (a SHA-256 of
    the pickled arguments), once, instead of computing it again: the same computation, done
    earlier. The parts run one after the other here (the process's other work keeps the other
    core busy). Parts not taken are dropped by the next call. Anything that goes wrong here
    (a file the certificate refuses) is left for :func:`certify_problem` to raise.

    Parameters
    ----------
    spec : ProblemSpec
        The problem, as :func:`certify_problem` will get it.
    scope : {"plant", "nominal", "set"}
        The scope :func:`certify_problem` will be asked for.

    Returns
    -------
    float
        Wall time, s.
    """
    t0 = time.perf_counter()
    _PREPARED.clear()
    if scope not in SCOPES or spec.n_joints != 2 or spec.robot.is_urdf:
        return time.perf_counter() - t0
    try:
        lmi = lmi_settings_of(spec)
        system = _nominal_system(spec, lmi)
    except (InputError, ProblemFileError):  # certify_problem says so
        return time.perf_counter() - t0
    # one after the other: beside the references and trials, which keep the other core busy
    with _Beside(1, record=True) as beside:
        _start_nominal(system, lmi, beside)
        if scope != "nominal":
            beside.start(_plant_decay, spec)
    _PREPARED.update(beside.started)
    return time.perf_counter() - t0


def _nominal_ilc(spec: ProblemSpec, setup: TrialSetup | None,
                 ilc_settings: IlcAnalysisSettings | None) -> IlcAnalysis:
    """The nominal lifted ILC analysis of the file's gains on the trial's horizon."""
    il = spec.ilc
    return ilc_convergence(
        spec.controller.Kp,
        spec.controller.Kd,
        il.kp,
        il.kd,
        sample_time_s=spec.simulation.sample_time_s,
        duration_s=spec.duration_s if setup is None else setup.duration_s,
        Delta_s=il.Delta_s,
        q_filter_cutoff_hz=il.q_filter_cutoff_hz,
        form=il.form,
        settings=ilc_settings,
    )


def _certify_beside(
    spec: ProblemSpec, scope: str, lmi: LmiSettings, system: ErrorSystem, t_sys: float,
    beside: _Beside, *, ilc_settings: IlcAnalysisSettings | None, robustness: bool,
    robustness_lifted: bool, setup: TrialSetup | None, figure: bool | FigureWorker,
) -> StabilityReport:
    """:func:`certify_problem` once the error system is built: the LMIs in ``beside``'s
    threads (started first, the longest solve, the plant's gain LMI, among them), the
    learning analyses and the figure in this one."""
    ilc = None
    if not isinstance(figure, bool):
        # the ILC analysis first (0.02-0.05 s): the figure's process, which has imported
        # matplotlib meanwhile, then draws while this process starts the LMIs
        ilc = _nominal_ilc(spec, setup, ilc_settings)
        figure.submit(ilc.omega_rad_s, ilc.condition, Delta_s=ilc.Delta_s,
                      q_filter_cutoff_hz=ilc.q_filter_cutoff_hz, analysed=ilc.analysed)
    plant = scope != "nominal"
    if plant:  # the plant's gain LMI first: the longest solve
        # its program is built here, before the other threads start and need the GIL, so
        # that its solve (which releases the GIL) starts at once
        pgain_f = beside.start(_solve_plant_gain, _plant_gain_program(spec, setup))
    nominal = _start_nominal(system, lmi, beside)
    if plant:
        pdec_f = beside.start(_plant_decay, spec)
    if ilc is None:
        ilc = _nominal_ilc(spec, setup, ilc_settings)
    t = time.perf_counter()
    sat = _saturation(spec, setup)
    t_sat = time.perf_counter() - t
    pil = None
    if plant:
        pil = _plant_learning(spec, scope, setup)
    drawn = None
    if not isinstance(figure, bool):
        drawn = (ilc, figure.result() or plot_ilc_condition(ilc))
    elif figure:
        drawn = (ilc, plot_ilc_condition(ilc))
    report = nominal(ilc, task=spec.task.name, scope=SCOPE_NAMES[scope],
                     caveats=_caveats(spec, sat))
    report = dataclasses.replace(report, figure=drawn)
    report.timings_s["model"] = t_sys
    if beside.prepared_s:  # the parts' times above are those of prepare_certificate
        report.timings_s["prepared"] = beside.prepared_s
    report.timings_s["saturation"] = t_sat
    margins: dict[str, Any] = {"learning_margin": LEARNING_MARGIN,
                               "learning_accuracy": LEARNING_ACCURACY}
    om = _observer_margin(spec)
    if om:
        margins["observer_integrator"] = om
    extra: dict[str, Any] = {"scope_key": scope, "parameters": _parameters(spec),
                             "saturation": sat, "margins": margins}
    if scope == "nominal":
        coverage = (
            ("learning law", "nominal model (lifted, h)"),
            ("decay LMI", "nominal model"),
            ("ISS-gain LMIs", "nominal model"),
        )
        return dataclasses.replace(report, coverage=coverage, **extra)
    assert pil is not None
    (pdec, why_dec), t_dec = pdec_f()
    report.timings_s["plant_ilc"] = pil.elapsed_s
    report.timings_s["plant_decay_lmi"] = t_dec
    learn_cover = "uncertainty set" if scope == "set" else "plant of the file"
    learn = (f"{learn_cover} (proven bound of the sampled RK4 loop's learning symbol"
             + (", and of its lifted operator on the trial's horizon" if pil.lifted else "")
             + ")" if pil.analysed else f"not analysed for the {learn_cover}")
    dec_cover = "plant of the file"
    sdec = None
    if scope == "set":
        from rcopt.set_lmi import certify_set_decay

        t = time.perf_counter()
        try:
            sdec = certify_set_decay(spec, tolerance=PLANT_DECAY_TOLERANCE)
            dec_cover = ("uncertainty set (its masses, inertias and payload; "
                         f"{sdec.n_boxes} sub-boxes, "
                         + ("one common P)" if sdec.common_P else "one P per sub-box)"))
        except InputError as err:
            why_dec, pdec = str(err), None
        report.timings_s["set_decay_lmi"] = time.perf_counter() - t
    (pgain, why_gain, t_gain), _ = pgain_f()  # its time with the build here
    report.timings_s["plant_gain_lmi"] = t_gain
    sgain, why_sgain = None, ""
    if scope == "set":
        sgain, why_sgain, report.timings_s["set_gain_lmi"] = _set_gain(spec, setup)
    if scope == "set" and sgain is not None:
        gain_cover = ("uncertainty set (its masses, inertias and payload; friction, "
                      "disturbance and base motion at the largest of their ranges; "
                      + PLANT_GAIN_INPUTS + ")")
        if sgain.gain.not_covered:
            gain_cover = ("only for the " + gain_cover + "; not covered: "
                          + ", ".join(sgain.gain.not_covered))
    elif pgain is None:
        gain_cover = "not covered"
    else:
        gain_cover = (("only for the plant of the file" if scope == "set" else "plant of the file")
                      + " (" + PLANT_GAIN_INPUTS + ")")
        if pgain.not_covered and not gain_cover.startswith("only "):
            gain_cover = "only for " + gain_cover
        if pgain.not_covered:
            gain_cover += "; not covered: " + ", ".join(pgain.not_covered)
    coverage = (
        ("learning law", learn),
        ("decay LMI", dec_cover if pdec is not None else "not covered"),
        ("gain LMI", gain_cover),
    )
    # The nominal ISS-gain LMIs are reported (summary, certificate.json) but, like the nominal
    # decay LMI, do not decide: the plant's gain LMI is the one about the plant.
    reasons: list[str] = []
    if pgain is None:
        reasons.append(f"gain LMI for the plant of the file: not covered: {why_gain}")
    elif not pgain.certified:
        reasons.append(f"gain LMI for the plant of the file: {pgain.reason}")
    if scope == "set":
        if sgain is None:
            reasons.append(f"gain LMI for the uncertainty set: not covered: {why_sgain}")
        elif not sgain.certified:
            reasons.append(f"gain LMI for the uncertainty set: {sgain.reason}")
    if not pil.certified:
        reasons.append(f"learning law for the {pil.scope}: {pil.verdict}: {pil.reason}")
    if not pil.analysed:
        # what the nominal lifted analysis found, for the loops the plant analysis does not cover
        reasons += [r.replace(":", " [nominal model]:", 1) for r in _ilc_reasons(ilc)]
    if pdec is None:
        reasons.append(f"decay LMI for the {learn_cover}: not covered: {why_dec}")
    elif sdec is not None:
        if not sdec.certified:
            reasons.append(f"decay LMI for the uncertainty set: {sdec.reason}")
    elif not pdec.certified:
        reasons.append(f"decay LMI for the plant of the file: {pdec.reason}")
    rob = None
    lifted = pil.analysed and (pil.q_filter_cutoff_hz is not None or pil.delta >= 2)
    if robustness and lifted and not robustness_lifted:
        margins["robustness_not_computed"] = ROBUSTNESS_NOT_COMPUTED
    elif robustness and pil.analysed:  # a Q-filter or delta >= 2: on the trial's horizon
        from rcopt.plant_margins import robustness_margins

        rob = robustness_margins(spec, margin=LEARNING_MARGIN, accuracy=LEARNING_ACCURACY,
                                 duration_s=None if setup is None else setup.duration_s)
        report.timings_s["robustness"] = rob.elapsed_s
    return dataclasses.replace(
        report, coverage=coverage, plant_ilc=pil, plant_decay=pdec, plant_gain=pgain,
        set_decay=sdec, set_gain=sgain, robustness=rob,
        certified=not reasons, reasons=tuple(reasons), **extra,
    )


def _law_why(c: Any) -> str:
    """Why the learning-law condition ``c`` does not certify, in a few words."""
    if c.status == "not analysed":
        return "is not analysed"
    if not c.holds:
        return "FAILS"
    if c.status.startswith("proven (long-horizon symbol"):
        return ("holds for the long-horizon symbol of the frozen loop only, not proven on the "
                "trial's horizon")
    return f"holds but is {c.status}, not proven"


def with_learning_law(report: StabilityReport, cond: Any) -> StabilityReport:
    """The report for a learning law other than PD (``[ilc].law``), from its conditions.

    :func:`certify_problem`'s ILC parts analyse the PD law of [ilc] kp, kd, Delta_s. When
    another law runs they do not decide: the law's own conditions do (``cond``, a
    :class:`rcopt.law_comparison.LawConditions`: ``law``, ``conditions``, a tuple of
    :class:`rcopt.learning.analysis.LawConvergence`, and ``as_dict()``;
    :func:`rcopt.law_comparison.certify_law` builds it). The law is certified for the scope
    only if every condition of that scope is proven and holds: for the nominal scope the
    model's conditions; for the plant or the set also the plant's condition, which is
    proven for the long-horizon symbol of the frozen loop only
    (:mod:`rcopt.learning.plant_symbol`) or estimated (a Lanczos lower bound of the norm of
    the plant's trial map) where that analysis does not cover the loop: such a law is shown
    with that number but never certified for the plant.
    """
    needed = [c for c in cond.conditions
              if report.scope_key != "nominal" or c.scope != "plant of the file"]
    failing = [c for c in needed if not (c.holds and c.status == "proven")]
    # one short line per failing condition (its reason, often long, is in its own line of the
    # summary and in the law's conditions of certificate.json)
    reasons = [f"learning law {cond.law} ({c.scope}): {c.condition}: " + _law_why(c)
               for c in failing]
    if not needed:
        reasons.append(f"learning law {cond.law}: no condition analysed")
    why = "; ".join(f"the condition on the {c.scope} {_law_why(c)}" for c in failing) or (
        "no condition analysed" if not needed else "")
    law = {**cond.as_dict(), "certified": not reasons, "why": why,
           "pd_analysis": "the certificate's ilc and plant.ilc parts analyse the PD law of "
           "[ilc] kp, kd, Delta_s, which does not run; they do not decide"}
    # the PD law's reasons do not decide either: only the LMIs' and the running law's do
    kept = tuple(r for r in report.reasons if not r.startswith("learning law"))
    plant = sorted({c.status for c in cond.conditions if c.scope == "plant of the file"})
    coverage = tuple((p, c) if p != "learning law" else
                     (p, f"{cond.law} law: model's linearisation at the nominal trial"
                      + ("" if report.scope_key == "nominal"
                         else "; its condition for the plant is "
                         + (" and ".join(plant) if plant else "not analysed")))
                     for p, c in report.coverage)
    all_reasons = kept + tuple(reasons)
    return dataclasses.replace(report, law=law, coverage=coverage,
                               certified=not all_reasons, reasons=all_reasons)


def certify_urdf(
    spec: ProblemSpec, *, scope: str = "plant", box: JointBox | None = None,
    setup: TrialSetup | None = None,
) -> BoxCertificate:
    """Certify a problem file whose ``[robot]`` is a URDF arm, over the URDF's joint box.

    :func:`rcopt.box_certificate.certify_urdf_problem` with this module's scope words and
    learning margins (docs/stability.md §7); ``rcopt verify`` calls it for URDF arms, and
    ``rcopt design`` with the task's joint box
    (:func:`rcopt.box_certificate.task_joint_box`).

    Parameters
    ----------
    spec : ProblemSpec
        With ``[robot].urdf``.
    scope : {"plant", "nominal", "set"}
        What to certify (``"set"`` is not covered for URDF arms: the verdict says so).
    box : rcopt.box_certificate.JointBox, optional
        A smaller box than the URDF's to cover (the scope then names it and its ranges).
    setup : rcopt.trial.TrialSetup, optional
        The trial whose horizon (N = T / h) the lifted bound covers, with a Q-filter or
        delta >= 2 (default the file's duration; with ``[design].free_duration`` the designed
        one differs); without either the symbol bound covers every horizon.

    Returns
    -------
    rcopt.box_certificate.BoxCertificate
        With ``certified``, ``reasons``, ``summary()``, ``verdict_line()``; its files are
        written by :func:`write_verification`.

    Raises
    ------
    InputError
        If the robot is not a URDF arm, or ``scope`` is not one of :data:`SCOPES`.
    """
    from rcopt.box_certificate import certify_urdf_problem

    if not spec.robot.is_urdf:
        raise InputError(f"{spec.source}: [robot] is a planar arm; expected [robot].urdf "
                         "(use certify_problem).")
    if scope not in SCOPES:
        raise InputError(f"scope = {scope!r}; expected one of {', '.join(map(repr, SCOPES))}.")
    return certify_urdf_problem(spec, scope=scope, scope_name=SCOPE_NAMES[scope],
                                margin=LEARNING_MARGIN, accuracy=LEARNING_ACCURACY, box=box,
                                setup=setup)


# ============================================================================================
# certificate.json (and metrics.json's stability section)
# ============================================================================================



def _cert_dict(c: LmiCertificate) -> dict[str, Any]:
    v = c.verification
    return {
        "kind": c.kind,
        "structure": c.structure,
        "certified": c.certified,
        "reason": c.reason,
        "solver": {"name": "CLARABEL", "success": c.success, "status": c.status},
        "alpha_per_s": c.alpha,
        "gamma": c.gamma,
        "P": c.P,
        "solve_margin": c.margin,
        "verification": None
        if v is None
        else {
            "passed": v.passed,
            "reason": v.reason,
            "margin": v.margin,
            "P_min_eig": v.P_min_eig,
            "P_condition": v.P_condition,
            "max_eig_grid": v.max_eig_grid,
            "between_grid_bound": v.between_grid_bound,
            "max_eig_proven": v.max_eig_proven,
            "max_eig_dense": v.max_eig_dense,
            "n_dense": v.n_dense,
        },
        "stats": {k: val for k, val in c.stats.items() if k != "solver_options"},
    }


def _plant_dict(report: StabilityReport) -> dict[str, Any] | None:
    """The plant (or set) parts: the learning analysis and the plant decay LMI."""
    if report.plant_ilc is None:
        return None
    pd = report.plant_decay
    pg = report.plant_gain
    sd = report.set_decay
    sg = report.set_gain
    return {
        "set_decay": None if sd is None else sd.as_dict(),
        "set_gain": None if sg is None else sg.as_dict(),
        "gain": None if pg is None else {
            "scope": pg.scope,
            "certified": pg.certified,
            "reason": pg.reason,
            "alpha_per_s": pg.alpha,
            "mu": pg.mu,
            "P": pg.P,
            "coordinates": (
                "P is for x' = T^-1 x, T = diag(scaling), x = [e; edot; tau_hat] (e = q - q_r) "
                "or [e; edot] without observer; input w = diag(input_scale) c w_hat"
            ),
            "scaling": pg.scaling,
            "input_scale_Nm": pg.input_scale,
            "input_bound_Nm": pg.input_bound,
            "rate_error_bound_rad_s": pg.rate_error_bound,
            "error_bound_rad": pg.error_bound,
            "worst_check": pg.worst_check,
            "inputs": None if pg.inputs is None else pg.inputs.as_dict(),
            "not_covered": list(pg.not_covered),
            "status": pg.status,
            "n_solves": pg.n_solves,
        },
        "ilc": report.plant_ilc.as_dict(),
        "decay": None if pd is None else {
            "scope": pd.scope,
            "certified": pd.certified,
            "reason": pd.reason,
            "alpha_per_s": pd.alpha,
            "P": pd.P,
            "coordinates": (
                "P is for x' = T^-1 x, T = diag(scaling), x = [e; edot; tau_tilde] (e = q - q_r)"
                " or [e; edot] without observer: x^T (T^-T P T^-1) x decays like exp(-2 alpha t)"
            ),
            "scaling": pd.scaling,
            "abscissa_per_s": pd.abscissa,
            "worst_check": pd.worst_check,
            "grid_points": pd.grid_points,
            "status": pd.status,
            "n_solves": pd.n_solves,
        },
    }


def certificate_dict(report: StabilityReport) -> dict[str, Any]:
    """The content of certificate.json, and of a design's ``metrics.json["stability"]``.

    The one serialiser of a :class:`StabilityReport` (layout: docs/stability.md, schema:
    ``$defs/certificate`` of docs/metrics.schema.json). Joints are numbered 1..n, matrices are
    nested lists (row-major), numbers that are not finite are ``None`` (JSON ``null``), and
    the result passes ``json.dumps(..., allow_nan=False)``.

    Parameters
    ----------
    report : StabilityReport
        From :func:`certify_problem` or :func:`stability_report`.

    Returns
    -------
    dict
        JSON-ready: str keys; str, bool, int, float, None, lists and dicts only.
    """
    s = report.system
    cv = s.cover
    ilc = report.ilc
    return json_ready({
        "rcopt_certificate": CERTIFICATE_VERSION,
        "task": report.task,
        "certified": report.certified,
        "scope": report.scope,
        "scope_key": report.scope_key,
        "verdict": report.verdict_line(),
        "coverage": [{"part": p, "covers": c} for p, c in report.coverage],
        "caveats": list(report.caveats),
        "reasons": list(report.reasons),
        "convention": (
            "x = [e; edot; tau_tilde] with e = q - q_d (formulation.md §2); "
            "A = [[0, I, 0], [-diag(Kp), -diag(Kd), Minv], [0, 0, -K(q)]], B_w = [0; 0; I]; "
            "K(q) = diag(K) (observer A) or diag(Y) Minv (observer B); joints numbered from 1; "
            "without observer x = [e; edot], A = [[0, I], [-diag(Kp), -diag(Kd)]], "
            "B_w = [0; I], input M^-1(q) tau_d"
        ),
        "settings": {
            "lmi": dataclasses.asdict(report.settings),
            "ilc": dataclasses.asdict(ilc.settings),
            "plant_decay": {"grid_step_deg": PLANT_GRID_STEP_DEG,
                            "relative_tolerance": PLANT_DECAY_TOLERANCE},
            "plant_gain": {"grid_step_deg": PLANT_GAIN_GRID_STEP_DEG, "grid": "theta2 in [0, pi]"},
        },
        "margins": report.margins,
        "parameters": report.parameters,
        "saturation": report.saturation,
        "plant": _plant_dict(report),
        "robustness": None if report.robustness is None else dataclasses.asdict(
            report.robustness),
        "law": ({"name": "pd", "certified": None, "conditions": [],
                 "pd_analysis": "the ilc and plant.ilc parts of this certificate"}
                if report.law is None else report.law),
        "error_system": {
            "n_joints": s.n_joints,
            "Kp": s.Kp,
            "Kd": s.Kd,
            "observer_form": s.observer_form,
            "observer_gain": s.observer_gain,
            "B_w": s.B_w,
            "G": s.G,
        },
        "configuration": {
            "joint": cv.joint + 1,
            "theta_min_rad": cv.theta_min_rad,
            "theta_max_rad": cv.theta_max_rad,
            "M0": cv.M0,
            "M1": cv.M1,
            "grid_rad": cv.grid_rad,
            "max_gap_rad": cv.max_gap_rad,
            "lambda_star": cv.lambda_star,
            "radius": cv.radius,
            "between_grid_factor": s.between_grid_factor,
            "Minv_grid": cv.Minv,
            "A_grid": s.A_grid(),
        },
        "decay": _cert_dict(report.decay),
        "gain_block": _cert_dict(report.gain_block),
        "gain_full": _cert_dict(report.gain_full),
        "ilc": {
            "form": ilc.form,
            "analysed": ilc.analysed,
            "verdict": ilc.verdict,
            "convergent": ilc.convergent,
            "reason": ilc.reason,
            "sample_time_s": ilc.sample_time_s,
            "duration_s": ilc.duration_s,
            "n_samples": ilc.n_samples,
            "Delta_s": ilc.Delta_s,
            "delta": ilc.delta,
            "q_filter_cutoff_hz": ilc.q_filter_cutoff_hz,
            "joints": [
                {
                    "joint": j.joint + 1,
                    "Kp": j.Kp,
                    "Kd": j.Kd,
                    "kp": j.kp,
                    "kd": j.kd,
                    "h1": j.h1,
                    "rho": j.rho,
                    "rho_method": j.rho_method,
                    "rho_reason": j.rho_reason,
                    "norm": j.norm,
                    "norm_method": j.norm_method,
                    "norm_upper_bound": j.norm_upper_bound,
                    "frequency_sup": j.frequency_sup,
                    "frequency_argmax_rad_s": j.frequency_argmax_rad_s,
                    "verdict": j.verdict,
                    "reason": j.reason,
                }
                for j in ilc.joints
            ],
        },
        "timings_s": dict(report.timings_s),
    })


# ============================================================================================
# stability.md and the figure
# ============================================================================================


def _fmt(x: float | None, spec: str = ".4g") -> str:
    return "-" if x is None else format(x, spec)


def _fmt_vec(x: Any, spec: str = ".3g") -> str:
    return "-" if x is None else "[" + ", ".join(format(float(v), spec) for v in x) + "]"


def render_markdown(report: StabilityReport, *, figure: str | None = FIGURE) -> str:
    """The stability section in Markdown (what ``rcopt verify`` writes to stability.md).

    Parameters
    ----------
    report : StabilityReport
        From :func:`certify_problem`.
    figure : str, optional
        Relative path of the ILC figure to link (None: no figure).

    Returns
    -------
    str
    """
    s, cv, ilc = report.system, report.system.cover, report.ilc
    lines = [
        f"## Stability: {report.task or 'design'}",
        "",
        f"**Overall: {'CERTIFIED' if report.certified else 'NOT CERTIFIED'} for "
        f"{report.scope}.**",
        "",
    ]
    if report.coverage:
        lines += ["| part | covers |", "|---|---|"]
        lines += [f"| {p} | {c} |" for p, c in report.coverage]
        lines.append("")
    lines += [f"- {r}" for r in report.reasons]
    lines += [f"- Caveat: {c}." for c in report.caveats]
    if report.saturation:
        lines.append(f"- Torque limit: {report.saturation['text']}.")
    om = report.margins.get("observer_integrator")
    if om:
        lines.append(f"- Observer: {om['text']}.")
    if report.reasons or report.caveats or report.saturation or om:
        lines.append("")
    pi, pd = report.plant_ilc, report.plant_decay
    if pi is not None:
        lines += [f"### Learning law and decay rate for the {pi.scope}", ""]
        lines.append(f"Learning: **{pi.verdict}**: {pi.reason}. Margin {pi.margin:g} (the "
                     f"verdict needs a bound below 1 - margin), accuracy of the bound "
                     f"{pi.accuracy:g}.")
        if pd is not None:
            lines.append("")
            lines.append(
                f"Decay LMI for the plant of the file ({pd.grid_points} points of theta2 with "
                f"a proven between-grid bound): "
                + (f"alpha = {pd.alpha:.4g} 1/s" if pd.certified else
                   f"not certified: {pd.reason}")
                + f"; spectral abscissa of the frozen system {pd.abscissa:.4g} 1/s."
            )
        sd = report.set_decay
        if sd is not None:
            lines.append("")
            lines.append(
                f"Decay LMI for every plant of the masses, inertias and payload of "
                f"[uncertainty] ({sd.n_boxes} sub-boxes, "
                + ("one common P" if sd.common_P else "one P per sub-box")
                + f", {sd.grid_points} points of theta2): "
                + (f"alpha = {sd.alpha:.4g} 1/s (numpy re-check passed; direct check at "
                   f"{sd.n_sampled} sampled plant-configuration pairs: largest eigenvalue "
                   f"{sd.sampled_max_eig:.3g})." if sd.certified else
                   f"not certified: {sd.reason}.")
            )
        sg = report.set_gain
        if sg is not None:
            g = sg.gain
            lines.append("")
            lines.append(
                "Gain LMI for every plant of the masses, inertias and payload of [uncertainty] "
                "(friction, disturbance amplitude and base vibration at the largest of their "
                f"ranges, as bounded inputs; {sg.n_rows} rows on {sg.grid_points} points of "
                "theta2): "
                + (f"alpha = {g.alpha:.4g} 1/s; inputs |w| <= {_fmt_vec(g.input_bound)} N m; "
                   f"first-trial error |e| <= {_fmt_vec(g.error_bound)} rad, |de| <= "
                   f"{_fmt_vec(g.rate_error_bound)} rad/s (proven, unsaturated; direct check "
                   f"at {sg.n_sampled} sampled pairs: largest eigenvalue "
                   f"{sg.sampled_max_eig:.3g})." if sg.certified else
                   f"not certified: {sg.reason}.")
                + ("" if not g.not_covered else " Not covered: " + ", ".join(g.not_covered) + ".")
            )
        pg = report.plant_gain
        if pg is not None:
            lines.append("")
            lines.append(
                "Gain LMI for the plant of the file (friction, disturbance, base motion and "
                "model error as bounded inputs, learning input zero): "
                + (f"alpha = {pg.alpha:.4g} 1/s; inputs |w| <= {_fmt_vec(pg.input_bound)} N m; "
                   f"first-trial error |e| <= {_fmt_vec(pg.error_bound)} rad, |de| <= "
                   f"{_fmt_vec(pg.rate_error_bound)} rad/s (proven, unsaturated)."
                   if pg.certified else f"not certified: {pg.reason}.")
                + ("" if not pg.not_covered else
                   " Not covered: " + ", ".join(pg.not_covered) + ".")
            )
        rb = report.robustness
        if rb is not None:
            lines.append("")
            lines.append(
                f"Robustness (monotone learning, proven): any uniform error of the link masses "
                f"and inertias up to {100 * rb.uniform_scale_error.certified_at:.1f} % of the "
                f"model, and any tip payload up to {rb.payload_kg.certified_at:.3g} kg on the "
                "plant of the file."
            )
        lines += ["", "The sections below are for the nominal model.", ""]
    lw = report.law
    if lw is not None and lw.get("name") != "pd":  # the law that runs decides the learning part
        lines += [f"### The learning law that runs: {lw['name']}", "",
                  ("Certified" if lw["certified"] else "Not certified") + f" for {report.scope} "
                  "(the learning-law sections for the PD law of [ilc] kp, kd, Delta_s do not "
                  "decide).", ""]
        for c in lw["conditions"]:
            verdict = ("not analysed" if c["status"] == "not analysed"
                       else ("holds" if c["holds"] else "FAILS") + f" ({c['status']})")
            lines.append(f"- {c['scope']}: {c['condition']}: **{verdict}**: {c['reason']}")
        if lw.get("finite_trial"):
            lines.append(f"- {lw['finite_trial']['text']}")
        lines += [f"- Not checked: {t}" for t in lw["not_checked"]]
        tc = lw.get("trials_in_cover")
        if tc:
            lines.append(f"- Simulated trials ({tc['method']}): {tc['text']}")
        lines.append("")
    lines += [
        "### Error system (formulation.md §2, corrected Eq. 17 of [1])",
        "",
        f"Kp = {s.Kp.tolist()} 1/s^2, Kd = {s.Kd.tolist()} 1/s, observer {s.observer_form} "
        f"with gain {s.observer_gain.tolist()}. theta2 covered over "
        f"[{math.degrees(cv.theta_min_rad):.1f}, {math.degrees(cv.theta_max_rad):.1f}] deg on "
        f"{cv.grid_rad.size} points (gap {math.degrees(cv.max_gap_rad):.2f} deg), with "
        f"||M^-1(theta2) - M^-1(theta_k)|| <= {np.max(cv.radius):.3g} 1/(kg m^2) between grid "
        f"points (lambda_min(M) >= {cv.lambda_star:.4g} kg m^2).",
        "",
        "| LMI | P | result | solver | verified | min eig P | cond P | max eig (proven) |"
        " max eig (dense) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for cert in (report.decay, report.gain_block, report.gain_full):
        v = cert.verification
        if cert.kind == "decay":
            res = f"alpha = {_fmt(cert.alpha)} 1/s"
        else:
            res = f"gamma = {_fmt(cert.gamma)}"
        lines.append(
            f"| {cert.kind} | {cert.structure} | {res if cert.certified else 'not certified'} | "
            f"{cert.status} | {'yes' if cert.certified else 'no'} | "
            f"{_fmt(v.P_min_eig if v else None)} | {_fmt(v.P_condition if v else None)} | "
            f"{_fmt(v.max_eig_proven if v else None)} | {_fmt(v.max_eig_dense if v else None)} |"
        )
    lines += ["", "### Learning law (formulation.md §3)", ""]
    qf = "none" if ilc.q_filter_cutoff_hz is None else f"{ilc.q_filter_cutoff_hz:g} Hz"
    if not ilc.analysed:
        lines += [f"Not analysed: {ilc.reason}.", ""]
    else:
        lines += [
            f"Lifted over N = {ilc.n_samples} samples (h = {ilc.sample_time_s:g} s, "
            f"T = {ilc.duration_s:g} s), Delta = {ilc.Delta_s:g} s (delta = {ilc.delta}), "
            f"Q-filter: {qf}.",
            "",
            "| joint | rho | method | norm | sup freq. condition | verdict |",
            "|---|---|---|---|---|---|",
        ]
        for j in ilc.joints:
            lines.append(
                f"| {j.joint + 1} | {'-' if j.rho is None else f'{j.rho:.4f}'} | "
                f"{j.rho_reason or j.rho_method} | {j.norm:.4f} | "
                f"{j.frequency_sup:.4f} at {j.frequency_argmax_rad_s:.4g} rad/s | {j.verdict} |"
            )
        lines += ["", f"Verdict: **{ilc.verdict}** ({ilc.reason}).", ""]
        if figure:
            lines += [f"![ILC frequency-domain condition]({figure})", ""]
    return "\n".join(lines) + "\n"


def plot_ilc_condition(ilc: IlcAnalysis) -> bytes:
    """The figure of ``|Q| |1 - e^{jw Delta} H|`` against frequency with the bound 1, as PNG.

    Parameters
    ----------
    ilc : IlcAnalysis
        From :func:`rcopt.ilc_convergence.ilc_convergence`; one curve per joint.

    Returns
    -------
    bytes
        The PNG file (700 x 400 pixels).
    """
    from rcopt._verify_figure import draw_ilc_condition

    return draw_ilc_condition(ilc.omega_rad_s, ilc.condition, Delta_s=ilc.Delta_s,
                              q_filter_cutoff_hz=ilc.q_filter_cutoff_hz, analysed=ilc.analysed)


# ============================================================================================
# The verification folder
# ============================================================================================


def verification_files(report: StabilityReport | BoxCertificate) -> dict[str, bytes]:
    """The files of a verification folder, in memory: name -> content.

    Parameters
    ----------
    report : StabilityReport

    Returns
    -------
    dict of str to bytes
        ``certificate.json`` (:func:`certificate_dict`), ``stability.md``
        (:func:`render_markdown`) and ``ilc_condition.png`` (:func:`plot_ilc_condition`).
    """
    if not isinstance(report, StabilityReport):  # a URDF arm's BoxCertificate
        return report.files()
    text = json.dumps(certificate_dict(report), indent=1, allow_nan=False) + "\n"
    drawn = report.figure
    return {
        "certificate.json": text.encode("utf-8"),
        "stability.md": render_markdown(report, figure=FIGURE).encode("utf-8"),
        FIGURE: drawn[1] if drawn is not None and drawn[0] is report.ilc
        else plot_ilc_condition(report.ilc),
    }


#: The one output-folder check (:func:`rcopt._output.check_output_dir`), under its old name.
check_verification_out = check_output_dir


def write_verification(
    report: StabilityReport | BoxCertificate, out_dir: str | Path, *, force: bool = False
) -> Path:
    """Write certificate.json, stability.md and ilc_condition.png to ``out_dir``, atomically.

    The files are made in memory (:func:`verification_files`), written into a temporary
    folder beside ``out_dir`` and renamed into place, so a failure never leaves half-written
    output. An existing non-empty ``out_dir`` is replaced only with ``force=True``.

    Parameters
    ----------
    report : StabilityReport
    out_dir : path
        The output folder.
    force : bool
        Replace an existing non-empty folder.

    Returns
    -------
    pathlib.Path
        ``out_dir``.

    Raises
    ------
    OutputExistsError
        If ``out_dir`` exists and is not empty and ``force`` is False, or is not a folder.
    """
    with atomic_output_dir(out_dir, force=force) as tmp:
        for name, content in verification_files(report).items():
            (tmp / name).write_bytes(content)
    return Path(out_dir)
