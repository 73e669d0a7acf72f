r"""Design of the zero-phase Q-filter of the PD law from its convergence analysis and the noise.

The PD law in scaled form sees, per joint, the decoupled map of formulation.md §3,
:math:`\ddot e + K_d\dot e + K_p e = w` (the ZOH discretisation with step h), so that with
the shift :math:`\Delta` and the filter Q the iteration acts at frequency :math:`\omega` as

.. math::

    w_{i+1} = Q\,(1 - e^{j\omega\Delta} H(e^{j\omega h}))\, w_i + \dots, \qquad
    H(z) = (k_p C_e + k_d C_v)(zI - A_d)^{-1}B_d ,

and it converges monotonically in l2 over a long horizon iff
:math:`\sup_\omega |Q(e^{j\omega h})|\,|L(\omega)| < 1` with the **learning factor**
:math:`L = 1 - e^{j\omega\Delta}H`. The filter is rcopt's forward-backward first-order
low-pass (:func:`rcopt.ilc.q_filter`): its causal half is the ZOH discretisation of
:math:`1/(1 + s/\omega_c)`, :math:`F(z) = (1 - a)/(z - a)`, :math:`a = e^{-\omega_c h}`, and
:math:`|Q| = |F|^2` (zero phase). Both are built and discretised with python-control
(``control.ss``, ``control.tf``, ``control.c2d``), so the designed cutoff is the value
``[ilc].q_filter_cutoff_hz`` takes and the filter simulated is the filter designed.

**The rule.** :math:`|Q|` grows with the cutoff at every frequency, so
:math:`c(f_c) = \sup_\omega |Q||L|` is non-decreasing in f_c, and the largest cutoff with
:math:`c(f_c) \le \gamma` (the target ``contraction``) is found by bisection: the widest
learning bandwidth that keeps the iteration monotone with the margin :math:`1 - \gamma`.
Above the frequency where the noise spectrum of the measured error exceeds the spectrum of the
error the learning should remove, the law learns mostly noise (and feeds it into every later
trial); when both spectra are given, the cutoff is the lower of the two frequencies.

Scope: the long-horizon (frequency-domain) condition of the decoupled nominal map of one
joint; the lifted operator at a finite horizon differs near the trial's ends (see
:func:`rcopt.ilc_convergence.ilc_frequency_condition`), and the plant differs from the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rcopt._validation import check_scalar, check_vector
from rcopt.errors import InputError

__all__ = [
    "QFilterDesign",
    "learning_factor",
    "q_filter_magnitude",
    "error_spectrum",
    "design_q_filter",
    "loop_responses",
    "predicted_error_psd",
    "monotone_cutoff",
    "q_filter_hint",
    "MONOTONE_TARGET",
]

#: The target of sup |Q||L| when a cutoff is designed for a problem file: 1 - the certificate's
#: learning margin (``rcopt.certificate.LEARNING_MARGIN`` = 1e-3), the threshold its verdict
#: compares the proven bound with.
MONOTONE_TARGET = 1.0 - 1e-3


def _omega(sample_time_s: float, omega_rad_s: Any | None) -> np.ndarray:
    nyq = math.pi / sample_time_s
    if omega_rad_s is None:
        return np.unique(np.concatenate([np.geomspace(0.1, nyq, 2000),
                                         np.linspace(0.0, nyq, 2001)]))
    return check_vector("omega_rad_s", omega_rad_s, nonnegative=True)


def learning_factor(
    Kp: float, Kd: float, kp: float, kd: float, *, sample_time_s: float, Delta_s: float,
    omega_rad_s: Any | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    r"""The learning factor :math:`L(\omega) = 1 - e^{j\omega\Delta}H(e^{j\omega h})`.

    Parameters
    ----------
    Kp, Kd : float
        Feedback gains, 1/s^2 and 1/s.
    kp, kd : float
        Learning gains of the scaled law, 1/s^2 and 1/s.
    sample_time_s : float
        h, s.
    Delta_s : float
        Time shift, s.
    omega_rad_s : array_like, optional
        Frequencies, rad/s (default: 4000 points up to pi / h).

    Returns
    -------
    omega_rad_s : numpy.ndarray, shape (F,)
    L : numpy.ndarray of complex, shape (F,)

    Examples
    --------
    >>> w, L = learning_factor(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=1e-3)
    >>> bool(abs(L[0]) < 1e-9), bool(np.abs(L).max() < 1.0)
    (True, True)
    """
    import control

    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    D = check_scalar("Delta_s", Delta_s, nonnegative=True)
    Kp_, Kd_ = check_scalar("Kp", Kp, positive=True), check_scalar("Kd", Kd, positive=True)
    kp_, kd_ = check_scalar("kp", kp), check_scalar("kd", kd)
    w = _omega(h, omega_rad_s)
    # e'' + Kd e' + Kp e = w, output kp e + kd e' (formulation.md §3), held input: ZOH
    sys_c = control.ss([[0.0, 1.0], [-Kp_, -Kd_]], [[0.0], [1.0]], [[kp_, kd_]], [[0.0]])
    sys_d = control.c2d(sys_c, h, method="zoh")
    H = np.asarray(control.frequency_response(sys_d, w).complex).reshape(-1)
    # [1] Eq. (18) / formulation.md §3: the iteration's symbol 1 - e^{jw Delta} H(e^{jwh})
    return w, 1.0 - np.exp(1j * w * D) * H


def q_filter_magnitude(cutoff_hz: float, sample_time_s: float, omega_rad_s: Any) -> np.ndarray:
    """|Q(e^{jwh})| = |F|^2 of the forward-backward first-order low-pass, F the ZOH
    discretisation of 1/(1 + s/w_c) (python-control), shape (F,).

    Examples
    --------
    >>> import numpy as np
    >>> round(float(q_filter_magnitude(20.0, 1e-3, [0.0])[0]), 12)
    1.0
    """
    import control

    fc = check_scalar("cutoff_hz", cutoff_hz, positive=True)
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    w = check_vector("omega_rad_s", omega_rad_s, nonnegative=True)
    wc = 2.0 * math.pi * fc
    F = control.c2d(control.tf([1.0], [1.0 / wc, 1.0]), h, method="zoh")
    return np.abs(np.asarray(control.frequency_response(F, w).complex).reshape(-1)) ** 2


def _q_magnitude_closed_form(cutoff_hz: float, sample_time_s: float, w: np.ndarray
                             ) -> np.ndarray:
    """|F|^2 of python-control's ZOH discretisation in closed form, F = (1 - a)/(z - a) with
    a = exp(-w_c h): the bisection's inner loop (c2d per call costs ~10 ms; the designed
    filter's curve is :func:`q_filter_magnitude`'s, equal to round-off)."""
    a = math.exp(-2.0 * math.pi * cutoff_hz * sample_time_s)
    return (1.0 - a) ** 2 / np.abs(np.exp(1j * w * sample_time_s) - a) ** 2


def error_spectrum(e: Any, sample_time_s: float, *, segment: int = 1024
                   ) -> tuple[np.ndarray, np.ndarray]:
    """One-sided power spectral density of a sampled error (Welch, Hann window).

    Parameters
    ----------
    e : array_like, shape (N,) or (N, n_joints)
        Signal, rad; several joints are summed.
    sample_time_s : float
        h, s.
    segment : int
        Welch segment length (samples), at most N.

    Returns
    -------
    frequencies_hz : numpy.ndarray, shape (F,)
    psd : numpy.ndarray, shape (F,)
        rad^2/Hz.
    """
    from scipy.signal import welch

    x = np.asarray(e, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 8:
        raise InputError(f"e has shape {x.shape}; expected (N,) or (N, n_joints), N >= 8.")
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    f, p = welch(x, fs=1.0 / h, nperseg=min(int(segment), x.shape[0]), axis=0)
    return f, p.sum(axis=1)


@dataclass(frozen=True, kw_only=True)
class QFilterDesign:
    """The designed Q-filter with the curves a report shows together."""

    cutoff_hz: float
    """The designed cutoff (``[ilc].q_filter_cutoff_hz``), Hz."""
    monotone_cutoff_hz: float
    """Largest cutoff with sup |Q||L| <= contraction, Hz (inf if no filter is needed)."""
    noise_cutoff_hz: float | None
    """Lowest frequency where the noise PSD exceeds the error PSD, Hz; None if not given or
    never."""
    contraction: float
    """sup_w |Q(w)||L(w)| at ``cutoff_hz``: the monotone-convergence factor per trial."""
    omega_rad_s: np.ndarray
    """Frequency grid, rad/s."""
    Q_magnitude: np.ndarray
    """|Q| on the grid."""
    learning_factor: np.ndarray
    """|L| on the grid (no filter)."""


def design_q_filter(
    Kp: float,
    Kd: float,
    kp: float,
    kd: float,
    *,
    sample_time_s: float,
    Delta_s: float,
    contraction: float = 0.999,
    noise_psd: tuple[Any, Any] | None = None,
    error_psd: tuple[Any, Any] | None = None,
    omega_rad_s: Any | None = None,
) -> QFilterDesign:
    """The largest monotone Q-filter bandwidth, capped where noise dominates (module docstring).

    Parameters
    ----------
    Kp, Kd, kp, kd : float
        Feedback and learning gains of one joint (scaled law), 1/s^2 and 1/s.
    sample_time_s, Delta_s : float
        h and the shift Delta, s.
    contraction : float
        Target gamma < 1 for sup |Q||L|: the error norm falls at least this much per trial's
        worth of unlearnt content; 1 - gamma is the margin.
    noise_psd, error_psd : tuple (frequencies_hz, psd), optional
        Spectra of the non-repeating noise in the measured error and of the error to be
        learnt (e.g. :func:`error_spectrum` of a trial and of the difference of two trials);
        both or neither.
    omega_rad_s : array_like, optional
        Frequency grid, rad/s.

    Returns
    -------
    QFilterDesign

    Examples
    --------
    With a shift of 5 samples the unfiltered iteration is not monotone (sup |L| > 1); the
    designed filter makes it so, with the target margin:

    >>> d = design_q_filter(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=5e-3)
    >>> bool(d.learning_factor.max() > 1), bool(d.contraction <= 0.999), round(d.cutoff_hz)
    (True, True, 591)

    formulation.md §3's rule of thumb, a cutoff below 1 / (2 (delta - 1/2) h) = 111 Hz where the
    band with |L| > 1 starts, is sufficient; the exact condition allows a wider filter because
    |L| exceeds 1 only slightly and the first-order filter rolls off gradually.
    """
    gamma = check_scalar("contraction", contraction, positive=True)
    if gamma >= 1.0:
        raise InputError(f"contraction = {gamma:g}; expected 0 < contraction < 1.")
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    w, L = learning_factor(Kp, Kd, kp, kd, sample_time_s=h, Delta_s=Delta_s,
                           omega_rad_s=omega_rad_s)
    absL = np.abs(L)
    nyq_hz = 0.5 / h

    def sup(fc: float) -> float:
        return float(np.max(_q_magnitude_closed_form(fc, h, w) * absL))

    lo = 1e-6 * nyq_hz
    if sup(lo) > gamma:
        raise InputError(
            f"no Q-filter cutoff above {lo:.3g} Hz gives sup |Q||L| <= {gamma:g} "
            f"(|L| reaches {absL.max():.3g} at low frequency); expected learning gains for "
            "which slow learning converges (check kp, kd and Delta)."
        )
    hi = 1e3 * nyq_hz  # |Q| -> 1 on the whole band
    if sup(hi) <= gamma:
        f_mono = math.inf
    else:
        for _ in range(80):  # bisection in log f: c(f) is non-decreasing
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if sup(mid) <= gamma else (lo, mid)
            if hi / lo < 1 + 1e-9:
                break
        f_mono = lo
    f_noise = None
    if (noise_psd is None) != (error_psd is None):
        raise InputError("noise_psd and error_psd: got one of them; expected both or neither.")
    if noise_psd is not None and error_psd is not None:
        fn, pn = (check_vector(f"noise_psd[{i}]", a) for i, a in enumerate(noise_psd))
        fe, pe = (check_vector(f"error_psd[{i}]", a) for i, a in enumerate(error_psd))
        grid = fe
        pn_on = np.interp(grid, fn, pn)
        above = np.nonzero((pn_on > pe) & (grid > 0))[0]
        f_noise = float(grid[above[0]]) if above.size else None
    fc = f_mono if f_noise is None else min(f_mono, f_noise)
    if not math.isfinite(fc):
        fc = nyq_hz  # no filter needed: the widest the simulator's filter takes
    Qm = q_filter_magnitude(fc, h, w)  # the designed filter, discretised by python-control
    return QFilterDesign(
        cutoff_hz=float(fc), monotone_cutoff_hz=float(f_mono), noise_cutoff_hz=f_noise,
        contraction=float(np.max(Qm * absL)), omega_rad_s=w, Q_magnitude=Qm,
        learning_factor=absL,
    )


def loop_responses(
    Kp: float, Kd: float, kp: float, kd: float, *, sample_time_s: float, Delta_s: float,
    omega_rad_s: Any,
) -> tuple[np.ndarray, np.ndarray]:
    r"""The learning factor L and the map :math:`G_e` from w to e of one joint, on a grid.

    :math:`G_e(z) = C_e (zI - A_d)^{-1} B_d` is the ZOH discretisation (python-control) of
    :math:`\ddot e + K_d \dot e + K_p e = w` read at e, so that :math:`H = k_p G_e + k_d G_v`
    and :math:`L = 1 - e^{j\omega\Delta} H` (:func:`learning_factor`).

    Returns
    -------
    L, G_e : numpy.ndarray of complex, shape (F,)

    Examples
    --------
    >>> L, G = loop_responses(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=1e-3,
    ...                       omega_rad_s=[0.0])
    >>> round(float(abs(G[0])) * 100, 9), round(float(abs(L[0])), 9)
    (1.0, 0.0)
    """
    import control

    w, L = learning_factor(Kp, Kd, kp, kd, sample_time_s=sample_time_s, Delta_s=Delta_s,
                           omega_rad_s=omega_rad_s)
    sys_c = control.ss([[0.0, 1.0], [-float(Kp), -float(Kd)]], [[0.0], [1.0]], [[1.0, 0.0]],
                       [[0.0]])
    Ge = control.frequency_response(
        control.ss2tf(control.c2d(sys_c, sample_time_s, method="zoh")), w)
    return L, np.asarray(Ge.complex).reshape(-1)


def predicted_error_psd(
    L: Any, G_e: Any, Q: Any, repeating_psd: Any, noise_psd: Any
) -> np.ndarray:
    r"""The PSD of the tracking error the PD iteration settles at, per frequency.

    With a repeating error :math:`e_1` (PSD :math:`S_r`) and a learning signal
    :math:`k_p e + k_d \dot e` whose non-repeating part (noise of the sensors and what does
    not repeat in the trial) is white from trial to trial with PSD :math:`S_n`, the iteration
    :math:`w_{i+1} = Q(w_i - e^{j\omega\Delta}(k_p e_i + k_d \dot e_i))` settles at

    .. math::

        S_{e,\infty} = \frac{|1 - Q|^2}{|1 - QL|^2} S_r
                       + \frac{|G_e|^2 |Q|^2}{1 - |QL|^2} S_n ,

    the first term the part a filter with Q < 1 leaves unlearnt, the second the noise the law
    feeds from trial to trial into w (a random walk where :math:`|QL| \to 1`; infinite where
    :math:`|QL| \ge 1`). The non-repeating error of the trial itself adds to both alike and is
    left out. Scope: the long-horizon linear decoupled map of one joint.

    Parameters
    ----------
    L, G_e : array_like of complex, shape (F,)
        :func:`loop_responses` on the spectra's frequencies.
    Q : array_like, shape (F,)
        The zero-phase filter's (real) response, 1 for none.
    repeating_psd : array_like, shape (F,)
        :math:`S_r`, rad^2/Hz.
    noise_psd : array_like, shape (F,)
        :math:`S_n` of the learning signal, (rad/s^2)^2/Hz in the scaled form.

    Returns
    -------
    numpy.ndarray, shape (F,)
        rad^2/Hz (inf where :math:`|QL| \ge 1` and the noise is not zero).

    Examples
    --------
    >>> import numpy as np
    >>> predicted_error_psd([0.5], [0.01], [1.0], [2.0], [0.0])  # Q = 1 learns all of it
    array([0.])
    """
    L_, G_, Q_ = (np.asarray(a) for a in (L, G_e, Q))
    Sr, Sn = np.asarray(repeating_psd, float), np.asarray(noise_psd, float)
    QL2 = np.abs(Q_ * L_) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        bias = np.abs(1.0 - Q_) ** 2 / np.abs(1.0 - Q_ * L_) ** 2 * Sr
        var = np.where(Sn > 0, np.abs(G_) ** 2 * np.abs(Q_) ** 2 * Sn
                       / np.where(QL2 < 1.0, 1.0 - QL2, 0.0), 0.0)
    return np.where(np.isfinite(bias), bias, 0.0) + var


def monotone_cutoff(
    Kp: float, Kd: float, kp: float, kd: float, *, sample_time_s: float, Delta_s: float,
    contraction: float = MONOTONE_TARGET,
) -> float:
    """The largest cutoff below the Nyquist frequency with sup |Q||L| <= contraction, Hz.

    :func:`design_q_filter`'s bisection, capped at 0.999 of the Nyquist frequency (the widest
    cutoff ``[ilc].q_filter_cutoff_hz`` takes) where it allows more.

    Examples
    --------
    >>> monotone_cutoff(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=5e-3)
    499.5
    >>> round(monotone_cutoff(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=5e-3,
    ...                       contraction=0.95), 1)
    375.6
    """
    d = design_q_filter(Kp, Kd, kp, kd, sample_time_s=sample_time_s, Delta_s=Delta_s,
                        contraction=contraction)
    return float(min(d.monotone_cutoff_hz, 0.999 * 0.5 / sample_time_s))


def q_filter_hint(ilc: Any, *, monotone: bool) -> str | None:
    """One line for ``rcopt verify`` when the PD iteration is not monotone because of the shift.

    Parameters
    ----------
    ilc : rcopt.ilc_convergence.IlcAnalysis
        The certificate's nominal analysis (gains per joint, h, Delta, delta, cutoff, form).
    monotone : bool
        Whether the certificate found the iteration monotone (nominal and, where analysed,
        the plant's loop).

    Returns
    -------
    str or None
        ``set [ilc].q_filter_cutoff_hz = <f> ...`` with the largest cutoff that keeps the
        margin on the nominal long-horizon map (:func:`monotone_cutoff`, the lowest over the
        joints), when the iteration is not monotone, the shift is two or more samples and the
        law is in the scaled form, and that cutoff is below the file's (none, or too wide);
        else None.

    Examples
    --------
    >>> from rcopt.ilc_convergence import ilc_convergence
    >>> a = ilc_convergence([100.0], [20.0], [100.0], [20.0], sample_time_s=1e-3,
    ...                     duration_s=0.5, Delta_s=5e-3)
    >>> q_filter_hint(a, monotone=False)[:40]
    'set [ilc].q_filter_cutoff_hz = 499.5 (th'
    """
    if monotone or not ilc.analysed or ilc.delta < 2 or ilc.form != "scaled":
        return None
    h, D = ilc.sample_time_s, ilc.Delta_s
    fc = min(monotone_cutoff(j.Kp, j.Kd, j.kp, j.kd, sample_time_s=h, Delta_s=D)
             for j in ilc.joints)
    now = ilc.q_filter_cutoff_hz
    if now is not None and now <= fc:
        return None  # the file's filter is not too wide by this analysis: something else
    return (f"set [ilc].q_filter_cutoff_hz = {fc:.4g} (the largest cutoff with sup |Q||L| <= "
            f"{MONOTONE_TARGET:g} on the nominal long-horizon map, delta = {ilc.delta} samples"
            + ("" if now is None else f"; the file's {now:g} Hz is wider")
            + "), or = \"design\" to weigh the file's noise too (docs/learning.md)")
