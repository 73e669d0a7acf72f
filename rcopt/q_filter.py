r"""The PD law's Q-filter of a problem file: ``[ilc].q_filter_cutoff_hz = "design"`` and its figure.

:func:`resolve_q_filter` turns the file's ``"design"`` into one number, once, before any long
work (``rcopt``'s commands call it right after loading the file, :func:`rcopt.pipeline.design`
at its start), so the simulation, the certificate, the C package and the report all use the
same cutoff. The rule, per joint and then the lowest over the joints (one filter for all):

1. **Convergence analysis.** The largest cutoff below the Nyquist frequency whose
   long-horizon condition keeps the certificate's margin,
   :math:`\sup_\omega |Q(e^{j\omega h})|\,|L(\omega)| \le 1 - 10^{-3}`, with the learning
   factor :math:`L = 1 - e^{j\omega\Delta}H` of the nominal decoupled map
   (:func:`rcopt.learning.q_design.monotone_cutoff`). Any cutoff up to it keeps the iteration
   monotone on that map.
2. **The measured noise spectrum**, where the file has anything that does not repeat
   (``[plant]`` noise, ``[plant.sensors]``, a varying disturbance, an initial-state error):
   two trials of the file's plant *without learning* (u_l = 0: the first trial of any run,
   twice, with the file's draws for trials 1 and 2). Their mean is the repeating error the law
   should learn (:math:`S_r`: the PSD of the mean measured error less the noise's share), their
   difference the non-repeating part of the learning signal the law feeds forward,
   :math:`k_p e_m + k_d \dot e_m` of the *measured* errors (:math:`S_n`: half the PSD of the
   difference; with encoder noise it is mostly the rate noise times k_d). The cutoff, among
   those of step 1, that minimises the predicted settled error power
   :math:`\sum_j \int S_{e,\infty}\,df` of
   :func:`rcopt.learning.q_design.predicted_error_psd`: a narrow filter leaves repeating
   error unlearnt, a wide one lets the noise random-walk in w where :math:`|QL|` is near 1.
   Without non-repeating conditions the two trials are equal and the rule is step 1's cutoff.

Scope: the nominal long-horizon map of each joint and these two trials' spectra (Welch,
1024-sample segments); the certificate (``rcopt verify``) proves or refutes the finite-horizon
and plant conditions for the number chosen.

:func:`q_filter_figure` draws |Q|, |L|, their product against 1 and the first and last
trials' error spectra on one frequency axis, for the report.
"""

from __future__ import annotations

import dataclasses
import io
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rcopt.ilc import delta_samples
from rcopt.learning.q_design import (
    MONOTONE_TARGET,
    error_spectrum,
    learning_factor,
    loop_responses,
    monotone_cutoff,
    predicted_error_psd,
    q_filter_magnitude,
)
from rcopt.problem import ProblemSpec
from rcopt.scenario import TrialConditions

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.simulation import SimulationResult, TrialSignals

__all__ = ["QFilterChoice", "resolve_q_filter", "q_filter_figure", "shows_q_filter_figure",
           "FIGURE_NAME", "FIGURE_CAPTION"]

#: Welch segment of the two trials' spectra (samples): about 1 Hz resolution at h = 1 ms.
SPECTRUM_SEGMENT = 1024
#: Candidate cutoffs of step 2 (geometric, from the lowest below up to step 1's cutoff).
CANDIDATES = 120
LOWEST_CANDIDATE_HZ = 0.5

FIGURE_NAME = "q_filter.png"
FIGURE_CAPTION = (
    "The PD law's Q-filter per frequency (joint 1's gains): |Q| of the zero-phase filter, the "
    "learning factor |L| = |1 - e^{jw Delta} H| (no filter), their product against 1 (below: "
    "monotone on the nominal long-horizon map), the cutoff marked; below, the PSD of the "
    "measured error in the first and the last trial (best method).")


@dataclass(frozen=True, kw_only=True)
class QFilterChoice:
    """The cutoff :func:`resolve_q_filter` designed, with the numbers behind it."""

    cutoff_hz: float
    """The designed ``[ilc].q_filter_cutoff_hz``, Hz."""
    monotone_cutoff_hz: float
    """Step 1: the largest cutoff with sup |Q||L| <= :data:`MONOTONE_TARGET` over the joints
    (at most 0.999 of the Nyquist frequency), Hz."""
    contraction: float
    """sup |Q||L| at :attr:`cutoff_hz`, the largest over the joints."""
    contraction_argmax_hz: float
    """Where it is attained, Hz."""
    noisy: bool
    """Whether the file has non-repeating conditions (step 2 ran)."""
    predicted_rms_rad: float | None
    """Predicted settled RMS error at the cutoff (step 2), rad; None without step 2."""
    predicted_rms_monotone_rad: float | None
    """The same at step 1's cutoff, rad."""
    reason: str
    """The line printed and kept in ``spec.ilc.q_filter_design``."""


def _gains(spec: ProblemSpec) -> list[tuple[float, float, float, float]]:
    c, il = spec.controller, spec.ilc
    return [(c.Kp[j], c.Kd[j], il.kp[j], il.kd[j]) for j in range(spec.n_joints)]


def _non_repeating(spec: ProblemSpec) -> bool:
    tc = TrialConditions.from_spec(spec)
    return any(bool(np.any(np.asarray(a) > 0)) for a in (
        tc.noise_torque_std, tc.q_noise_std, tc.dq_noise_std, tc.amplitude_rel_std,
        tc.phase_std_rad, tc.initial_q_std, tc.initial_dq_std))


def _measured(tr: TrialSignals) -> tuple[np.ndarray, np.ndarray]:
    q_m = tr.q if tr.q_m is None else tr.q_m
    dq_m = tr.dq if tr.dq_m is None else tr.dq_m
    return tr.q_r - q_m, tr.dq_r - dq_m


def _two_trials_without_learning(spec: ProblemSpec) -> SimulationResult:
    from rcopt.simulation import simulate

    n = spec.n_joints
    quiet = dataclasses.replace(spec, ilc=dataclasses.replace(
        spec.ilc, law="pd", kp=(0.0,) * n, kd=(0.0,) * n, q_filter_cutoff_hz=None,
        q_filter_design=None))
    return simulate(quiet, iterations=2, progress=False)


def _spectra(spec: ProblemSpec, res: SimulationResult
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frequencies (Hz) and, per joint (rows), S_r of the position error (rad^2/Hz) and S_n of
    the learning signal kp e_m + kd de_m."""
    h = res.sample_time_s
    seg = min(SPECTRUM_SEGMENT, res.first.t.size)
    (e1, de1), (e2, de2) = _measured(res.first), _measured(res.last)
    kp, kd = np.asarray(spec.ilc.kp), np.asarray(spec.ilc.kd)
    Sr, Sn = [], []
    for j in range(spec.n_joints):
        f, p_mean = error_spectrum(0.5 * (e1[:, j] + e2[:, j]), h, segment=seg)
        _, p_diff = error_spectrum(e1[:, j] - e2[:, j], h, segment=seg)
        s1 = kp[j] * e1[:, j] + kd[j] * de1[:, j]
        s2 = kp[j] * e2[:, j] + kd[j] * de2[:, j]
        _, p_sdiff = error_spectrum(s1 - s2, h, segment=seg)
        # the mean holds half the noise's variance: PSD(e1 - e2) / 4 of it
        Sr.append(np.maximum(p_mean - 0.25 * p_diff, 0.0))
        Sn.append(0.5 * p_sdiff)
    return f, np.array(Sr), np.array(Sn)


def _contraction(spec: ProblemSpec, cutoff_hz: float) -> tuple[float, float]:
    h, D = spec.simulation.sample_time_s, spec.ilc.Delta_s
    w = np.unique(np.concatenate([np.geomspace(0.1, math.pi / h, 2000),
                                  np.linspace(0.0, math.pi / h, 2001)]))
    Q = q_filter_magnitude(cutoff_hz, h, w)
    best, at = -1.0, 0.0
    for g in sorted(set(_gains(spec))):  # joints with the same gains: one curve
        L, _ = loop_responses(*g, sample_time_s=h, Delta_s=D, omega_rad_s=w)
        c = Q * np.abs(L)
        k = int(np.argmax(c))
        if c[k] > best:
            best, at = float(c[k]), float(w[k] / (2 * math.pi))
    return best, at


def resolve_q_filter(spec: ProblemSpec) -> tuple[ProblemSpec, QFilterChoice | None]:
    """Design the cutoff of a file's ``q_filter_cutoff_hz = "design"`` (module docstring).

    Parameters
    ----------
    spec : ProblemSpec
        From :func:`rcopt.problem.load_problem`.

    Returns
    -------
    spec : ProblemSpec
        ``spec`` itself when it asks for no design (a number, no filter, or already resolved);
        else a copy whose ``ilc.q_filter_cutoff_hz`` is the designed cutoff and whose
        ``ilc.q_filter_design`` is the reason line.
    choice : QFilterChoice or None

    Examples
    --------
    >>> import dataclasses
    >>> from rcopt.problem import load_problem, problems_dir
    >>> spec = load_problem(problems_dir() / "painting.toml")
    >>> ask = dataclasses.replace(spec, ilc=dataclasses.replace(
    ...     spec.ilc, Delta_s=0.005, q_filter_design="requested"))
    >>> done, choice = resolve_q_filter(ask)
    >>> done.ilc.q_filter_cutoff_hz, choice.noisy
    (499.5, False)
    """
    il = spec.ilc
    if il.q_filter_design != "requested":
        return spec, None
    h, D = spec.simulation.sample_time_s, il.Delta_s
    gains = _gains(spec)
    f_mono = min(monotone_cutoff(*g, sample_time_s=h, Delta_s=D) for g in set(gains))
    noisy = _non_repeating(spec)
    fc, rms, rms_mono = f_mono, None, None
    if noisy:
        f, Sr, Sn = _spectra(spec, _two_trials_without_learning(spec))
        w = 2 * math.pi * f
        resp = [loop_responses(*g, sample_time_s=h, Delta_s=D, omega_rad_s=w) for g in gains]
        cands = np.geomspace(min(LOWEST_CANDIDATE_HZ, f_mono), f_mono, CANDIDATES)

        def power(cutoff: float) -> float:
            Q = q_filter_magnitude(cutoff, h, w)
            return float(sum(np.trapezoid(predicted_error_psd(L, G, Q, Sr[j], Sn[j]), f)
                             for j, (L, G) in enumerate(resp)))

        powers = np.array([power(c) for c in cands])
        k = int(np.flatnonzero(powers <= powers.min() * (1 + 1e-9))[-1])  # ties: the wider
        fc = float(cands[k])
        rms, rms_mono = math.sqrt(powers[k]), math.sqrt(powers[-1])
    contraction, at = _contraction(spec, fc)
    nyq = 0.5 / h
    reason = (f"Q-filter cutoff designed: {fc:.4g} Hz (sup|Q||L| = {contraction:.4f} at "
              f"{at:.3g} Hz; monotone up to {f_mono:.4g} Hz by the convergence analysis, "
              f"sup|Q||L| <= {MONOTONE_TARGET:g}"
              + (f", the Nyquist frequency {nyq:g} Hz capping it" if f_mono >= 0.999 * nyq
                 else "") + "; ")
    if noisy:
        reason += (f"the noise of two trials without learning: predicted settled RMS error "
                   f"of the part the filter acts on {rms:.3g} rad at {fc:.4g} Hz against "
                   f"{rms_mono:.3g} rad at {f_mono:.4g} Hz)")
    else:
        reason += "no non-repeating conditions in the file: no noise to weigh)"
    out = dataclasses.replace(spec, ilc=dataclasses.replace(
        il, q_filter_cutoff_hz=fc, q_filter_design=reason))
    return out, QFilterChoice(
        cutoff_hz=fc, monotone_cutoff_hz=f_mono, contraction=contraction,
        contraction_argmax_hz=at, noisy=noisy, predicted_rms_rad=rms,
        predicted_rms_monotone_rad=rms_mono, reason=reason)


def shows_q_filter_figure(spec: ProblemSpec) -> bool:
    """Whether the report shows :func:`q_filter_figure`: the PD law runs and has a Q-filter
    (given or designed) or a shift of two or more samples (where the unfiltered iteration is
    not monotone). With delta = 1 and no filter the learning factor is below 1 everywhere and
    the certificate's figure says all there is (and the default report stays as it was)."""
    il = spec.ilc
    if il.law != "pd":
        return False
    return il.q_filter_cutoff_hz is not None or delta_samples(
        il.Delta_s, spec.simulation.sample_time_s) >= 2


def q_filter_figure(spec: ProblemSpec, simulation: SimulationResult) -> bytes:
    """|Q|, |L|, |Q||L| against 1 and the error spectra of the first and last trials (PNG).

    The curves use joint 1's gains (python-control's ZOH responses on a frequency grid up to
    the Nyquist frequency); the spectra are :func:`rcopt.learning.q_design.error_spectrum` of
    the measured error q_r - q_m (all joints summed) of the simulation's first and last trial.

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> from rcopt.simulation import simulate
    >>> spec = load_problem(problems_dir() / "painting.toml")
    >>> png = q_filter_figure(spec, simulate(spec, iterations=2, progress=False))
    >>> png[:4] == b"\\x89PNG"
    True
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import LogFormatter

    h, il = spec.simulation.sample_time_s, spec.ilc
    nyq = 0.5 / h
    f = np.geomspace(0.05, nyq, 600)
    w = 2 * math.pi * f
    _, L = learning_factor(*_gains(spec)[0], sample_time_s=h, Delta_s=il.Delta_s,
                           omega_rad_s=w)
    fc = il.q_filter_cutoff_hz
    Q = np.ones_like(f) if fc is None else q_filter_magnitude(fc, h, w)
    # fixed margins, major grid lines only: the constrained layout and the log axes' minor
    # ticks were 80 % of the drawing time
    fig = Figure(figsize=(8.0, 5.6), dpi=100)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.94, bottom=0.09, hspace=0.08)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    top.semilogx(f, Q, color="C0", label="|Q|" + ("" if fc is not None else " (no filter)"))
    top.semilogx(f, np.abs(L), color="C1", label="|L| = |1 - e^{jw Delta} H|")
    top.semilogx(f, Q * np.abs(L), color="C3", lw=2, label="|Q| |L|")
    top.axhline(1.0, color="k", lw=0.8, ls="--")
    k = int(np.argmax(Q * np.abs(L)))
    top.plot([f[k]], [Q[k] * abs(L[k])], "o", color="C3", ms=4)
    top.annotate(f"sup {Q[k] * abs(L[k]):.4f}", (f[k], Q[k] * abs(L[k])),
                 textcoords="offset points", xytext=(-70, 6), fontsize=8)
    top.set_ylim(0.0, max(1.15, float(np.max(np.abs(L))) * 1.05))
    top.set_ylabel("gain")
    why = "" if il.q_filter_design is None else " (designed)"
    top.set_title(f"PD law, Delta = {il.Delta_s * 1e3:g} ms (delta = "
                  f"{delta_samples(il.Delta_s, h)}), Q: "
                  + ("none" if fc is None else f"{fc:.4g} Hz{why}"), fontsize=10)
    seg = min(SPECTRUM_SEGMENT, simulation.first.t.size)
    for tr, color in ((simulation.first, "C7"), (simulation.last, "C2")):
        fe, p = error_spectrum(_measured(tr)[0], h, segment=seg)
        bottom.loglog(fe[1:], p[1:], color=color, lw=0.9, label=f"trial {tr.trial}")
    bottom.set_ylabel("error PSD (rad^2/Hz)")
    bottom.set_xlabel("frequency (Hz)")
    for ax in (top, bottom):
        if fc is not None:
            ax.axvline(fc, color="C0", lw=0.8, ls=":",
                       label=f"cutoff {fc:.4g} Hz" if ax is top else None)
        ax.grid(True, which="major", lw=0.3)
        ax.minorticks_off()
        ax.legend(fontsize=8, loc="lower left")
    bottom.set_xlim(f[0], nyq)
    plain = LogFormatter(labelOnlyBase=True)  # plain text: no mathtext to lay out per label
    for axis in (bottom.xaxis, bottom.yaxis):
        axis.set_major_formatter(plain)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()
