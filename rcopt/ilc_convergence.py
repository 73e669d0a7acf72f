r"""Lifted ILC convergence: does the learning law converge from trial to trial?

The anticipatory PD-type learning law of :mod:`rcopt.ilc` with the scaled form
``u_l = M(q_r) w`` gives, per joint, the exact lifted iteration of formulation.md §3,

.. math::

    W_{i+1} = Q (I - S_\Delta H) W_i + \text{const}, \qquad H = k_p G_e + k_d G_v,

with :math:`G_e, G_v` the lower-triangular Toeplitz matrices of the ZOH Markov parameters of
:math:`\ddot e + K_d \dot e + K_p e = w`, :math:`S_\Delta` the shift by
:math:`\delta = \Delta / h` samples and :math:`Q` the zero-phase Q-filter of
:func:`rcopt.ilc.q_filter` (the filter simulated is the filter proven: the operator below calls
the simulator's own filter). Per joint this module computes the spectral radius (asymptotic
convergence), the 2-norm (monotonic convergence in l2) and the frequency-domain condition
:math:`\sup_\omega |Q| |1 - e^{j\omega\Delta} H(e^{j\omega h})| < 1`, with FFT Toeplitz
products and Krylov methods that scale to long horizons (:func:`ilc_convergence`). No LMI, no
cvxpy and no configuration dependence: the LMI certificates of the feedback loop live in
:mod:`rcopt.stability`, the certificate of a problem file in :mod:`rcopt.certificate`.

The numerical budgets (Lanczos tolerance and steps, ARPACK and Arnoldi budgets, the frequency
grid) are an :class:`IlcAnalysisSettings`.

[1] Wang et al. (2021), *Repetitive Control Scheme of Robotic Manipulators Based on Improved
B-Spline Function*, Complexity 2021; corrected in docs/formulation.md.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import LinAlgError, cholesky_banded, expm
from scipy.linalg.blas import dtbmv
from scipy.sparse.linalg import ArpackError, ArpackNoConvergence, LinearOperator, eigs

from rcopt._validation import check_choice, check_positive_settings, check_scalar, check_vector
from rcopt.errors import InputError
from rcopt.ilc import q_filter_pole, q_filter_with_pole

__all__ = [
    "IlcAnalysisSettings",
    "IlcJointAnalysis",
    "IlcAnalysis",
    "ilc_markov_parameters",
    "lifted_ilc_operator",
    "lifted_ilc_matrix",
    "ilc_frequency_condition",
    "ilc_convergence",
    "VERDICTS",
]

#: Verdicts of the ILC analysis, best first.
VERDICTS = ("monotonic", "asymptotic", "not convergent", "not analysed")


@dataclass(frozen=True, kw_only=True)
class IlcAnalysisSettings:
    """Numerical budgets of the lifted ILC analysis (the defaults are what rcopt always used).

    None of these changes what is analysed, only how hard the Krylov methods try and where the
    frequency-domain condition is sampled.

    Examples
    --------
    >>> IlcAnalysisSettings().lanczos_max_steps
    300
    >>> IlcAnalysisSettings(lanczos_tol=0.0)
    Traceback (most recent call last):
    ...
    rcopt.errors.InputError: IlcAnalysisSettings.lanczos_tol = 0.0; expected a number > 0.
    """

    lanczos_tol: float = 1e-7
    """Lanczos stops when the top Ritz value of ``X^T X`` changes by less than this, relative
    (dimensionless); checked every 10 steps."""
    lanczos_max_steps: int = 300
    """Largest number of Lanczos steps for the norm ``||Q (I - S H)||_2``."""
    arpack_tol: float = 1e-10
    """Relative accuracy asked of ARPACK for the eigenvalues behind rho (dimensionless)."""
    arpack_eigenvalues: int = 4
    """Number of eigenvalues of largest magnitude ARPACK computes (``k``)."""
    arpack_ncv: int = 40
    """Largest number of Lanczos/Arnoldi vectors ARPACK keeps (``ncv``; capped at N - 1)."""
    arpack_maxiter: int = 40
    """ARPACK restarts (rho is computed only where it decides the verdict: the norm is not
    below 1)."""
    arnoldi_steps: int = 200
    """Arnoldi steps of the rho estimate where ARPACK cannot converge."""
    frequency_log_points: int = 2000
    """Log-spaced frequencies of the default grid, from ``frequency_min_rad_s`` to pi / h."""
    frequency_linear_points: int = 2001
    """Linearly spaced frequencies of the default grid, from 0 to pi / h."""
    frequency_min_rad_s: float = 0.1
    """Lowest frequency of the log-spaced part of the default grid, rad/s."""
    bound_min_tail: float = 1e-6
    """Smallest budget of the proven norm bound's truncation term ``||Q|| ||S|| sum_{k>=L} |h_k|``
    (the budget is a quarter of ``1 - lower bound``, clipped to [this, ``bound_max_tail``])."""
    bound_max_tail: float = 1e-2
    """Largest budget of the truncation term of the proven norm bound (dimensionless)."""
    bound_max_lags: int = 2000
    """Most Markov parameters kept in the proven norm bound (its banded Cholesky costs
    O(N L^2))."""
    bound_first_step: float = 1e-7
    """Relative step above the Lanczos value at which the banded Cholesky test is tried first;
    then at ``lower + tail / 4``, ``lower + tail`` (``||X_L|| <= ||X|| + tail``) and
    ``(lower + tail) (1 + 3e-3)``, ``(1 + 3e-2)`` (``bound_attempts`` tries in all)."""
    bound_attempts: int = 5
    """Tries of the banded Cholesky test before the bound is given up (reported as inf)."""

    def __post_init__(self) -> None:
        check_positive_settings(self)


_DEFAULT_SETTINGS = IlcAnalysisSettings()


def ilc_markov_parameters(
    Kp: float, Kd: float, sample_time_s: float, n_samples: int
) -> tuple[np.ndarray, np.ndarray]:
    r"""ZOH Markov parameters of ``e'' + Kd e' + Kp e = w`` (one joint, formulation.md §3).

    .. math::

        g_e[m] = C_e A_d^m B_d, \quad g_v[m] = C_v A_d^m B_d, \qquad
        A_d = e^{A_c h}, \; B_d = \int_0^h e^{A_c s} ds\, B_c,

    so that with ``W = [w(0), ..., w((N-1)h)]`` and ``E = [e(h), ..., e(Nh)]`` the lifted maps
    ``E = G_e W + E_free`` and ``Edot = G_v W + Edot_free`` are the lower-triangular Toeplitz
    matrices with first columns ``g_e`` and ``g_v``.

    Parameters
    ----------
    Kp, Kd : float
        Feedback gains, 1/s^2 and 1/s.
    sample_time_s : float
        h, s.
    n_samples : int
        N.

    Returns
    -------
    g_e : numpy.ndarray, shape (N,)
        Position Markov parameters, s^2 (rad per rad/s^2 held over one sample).
    g_v : numpy.ndarray, shape (N,)
        Velocity Markov parameters, s.

    Examples
    --------
    >>> g_e, g_v = ilc_markov_parameters(100.0, 20.0, 1e-3, 4)
    >>> bool(abs(g_v[0] - 1e-3) < 2e-5 and abs(g_e[0] - 0.5e-6) < 1e-8)
    True
    """
    kp = check_scalar("Kp", Kp)
    kd = check_scalar("Kd", Kd)
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    n = check_scalar("n_samples", n_samples, positive=True, integer=True)
    big = np.zeros((3, 3))
    big[:2, :2] = [[0.0, 1.0], [-kp, -kd]]
    big[1, 2] = 1.0
    E = expm(big * h)  # [[A_d, B_d], [0, 1]]
    Ad = E[:2, :2]
    n = int(n)
    out = np.empty((n, 2))
    out[0] = E[:2, 2]
    # Doubling instead of N sequential 2x2 products: rows [k, 2k) are A_d^k times rows [0, k),
    # so log2(N) vectorised steps. It rounds differently from the sequential recursion (6e-15
    # of max |g| at N = 40000; only the tail entries below 1e-150 differ more, relatively).
    k, Ak = 1, Ad
    while k < n:
        m = min(k, n - k)
        out[k : k + m] = out[:m] @ Ak.T
        Ak = Ak @ Ak
        k += m
    return out[:, 0].copy(), out[:, 1].copy()


def _fft_length(n: int) -> int:
    """Smallest even ``2^a 3^b 5^c >= n``: a length numpy's FFT handles fast.

    Examples
    --------
    >>> _fft_length(79999), _fft_length(11999), _fft_length(7)
    (80000, 12000, 8)
    """
    best = 1 << max(1, (int(n) - 1).bit_length())  # the next power of two is 5-smooth
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            q = 2 * p35  # even, so rfft/irfft round-trip exactly
            while q < n:
                q *= 2
            best = min(best, q)
            p35 *= 3
        p5 *= 5
    return best


class _SingleThreadedBlas:
    """Context manager: every loaded OpenBLAS on one thread inside, its count restored after.

    LAPACK's banded Cholesky makes thousands of small BLAS calls on W-wide blocks; threaded,
    each can wait a whole scheduler slice for its worker threads on a shared machine
    (measured: ``cholesky_banded`` of the 632 x 40 000 band took 32 s at load 4 on 2 cores,
    about 1 s single-threaded). OpenBLAS is found among the process' mapped libraries (Linux)
    and driven through its ``*openblas_set_num_threads*`` entry (plain, ``scipy_`` prefixed,
    ``64_`` suffixed), as threadpoolctl does; where there is none this does nothing.
    """

    _libs: list[tuple[object, object]] | None = None

    @classmethod
    def _find(cls) -> list[tuple[object, object]]:
        if cls._libs is None:
            import ctypes

            found = []
            try:
                with open("/proc/self/maps", encoding="utf-8") as f:
                    paths = {ln.split()[-1] for ln in f if "openblas" in ln.lower()}
            except OSError:
                paths = set()
            for path in sorted(paths):
                try:
                    lib = ctypes.CDLL(path)
                except OSError:
                    continue
                for pre, suf in (("", ""), ("scipy_", ""), ("scipy_", "64_"), ("", "64_")):
                    get = getattr(lib, f"{pre}openblas_get_num_threads{suf}", None)
                    put = getattr(lib, f"{pre}openblas_set_num_threads{suf}", None)
                    if get is not None and put is not None:
                        found.append((get, put))
                        break
            cls._libs = found
        return cls._libs

    def __enter__(self) -> _SingleThreadedBlas:
        self._saved = []
        for get, put in self._find():
            self._saved.append((put, int(get())))
            put(1)
        return self

    def __exit__(self, *exc: object) -> None:
        for put, n in self._saved:
            put(n)


def _dot_rows(V: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``V @ w`` for a (k, N) block of Krylov vectors, in numpy's own loops.

    A matrix-vector product is memory-bound, so BLAS threads gain nothing here; on a shared
    machine each threaded BLAS call can wait a whole scheduler slice for its worker threads
    (measured: 28 ms instead of 0.02 ms for one norm of 40 000 numbers under load 6 on 2 cores).
    """
    return np.einsum("ij,j->i", V, w)


def _combine_rows(V: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``V^T c = sum_i c_i V[i]``, in numpy's own loops (see :func:`_dot_rows`)."""
    return np.einsum("i,ij->j", c, V)


#: Bytes of Krylov basis columns a fused Gram-Schmidt pass keeps in cache at a time.
_GS_CHUNK_BYTES = 1 << 19


def _cgs2(V: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Classical Gram-Schmidt twice: ``w <- (I - V^T V)^2 w`` in place; returns ``c1 + c2``.

    ``c1 = V w``, ``w1 = w - V^T c1``, ``c2 = V w1``, ``w2 = w1 - V^T c2``: the same two
    projections as before, but the second product ``V w1`` is taken column chunk by column
    chunk right after ``w1`` is formed there, while that chunk of V is in cache, so V (64 MB
    for 200 vectors of 40 000) is read from memory three times, not four. Matrix-vector
    products by BLAS: call inside :class:`_SingleThreadedBlas` (threaded, each call can wait
    for its worker threads on a shared machine).
    """
    k, n = V.shape
    c1 = V @ w
    c2 = np.zeros(k)
    step = max(256, _GS_CHUNK_BYTES // (8 * k))
    for j0 in range(0, n, step):
        blk = V[:, j0 : j0 + step]
        wj = w[j0 : j0 + step]
        wj -= c1 @ blk
        c2 += blk @ wj
    w -= c2 @ V
    return c1 + c2


def _norm(w: np.ndarray) -> float:
    """Euclidean norm without a (threaded) BLAS call (see :func:`_dot_rows`)."""
    return math.sqrt(float(np.einsum("i,i->", w, w)))


class _Lifted:
    """Fast matvecs of ``X = Q (I - S_Delta H)`` and ``X^T`` for one joint (O(N log N)).

    ``H v`` is a linear convolution with the first column ``h``, done by one real FFT pair
    of a 5-smooth length ``L >= 2N - 1`` (no wrap-around) with ``rfft(h, L)`` computed once;
    ``H^T v`` is the matching correlation, ``irfft(conj(rfft(h, L)) rfft(v, L))[:N]``. The
    shift is a slice, the Q-filter the simulator's own recursive filter (O(N)).
    """

    def __init__(self, h_col: np.ndarray, delta: int, a: float | None) -> None:
        self.n = n = h_col.size
        self.h0 = float(h_col[0])
        self.delta = delta
        self.nfft = _fft_length(2 * n - 1)
        self.Hf = np.fft.rfft(h_col, self.nfft)
        self.Hf_conj = np.conj(self.Hf)
        self.a = a

    def _H(self, v: np.ndarray) -> np.ndarray:
        return np.fft.irfft(np.fft.rfft(v, self.nfft) * self.Hf, self.nfft)[: self.n]

    def _HT(self, v: np.ndarray) -> np.ndarray:
        return np.fft.irfft(np.fft.rfft(v, self.nfft) * self.Hf_conj, self.nfft)[: self.n]

    def _S(self, x: np.ndarray) -> np.ndarray:
        # [1] Eq. (18) / formulation.md §3: w(t) is updated from e(t + Delta) = E[t + delta - 1];
        # past the horizon the last sample e(T) is held; for delta = 0 row 0 is the free e(0).
        n, d = self.n, self.delta
        y = np.empty(n)
        if d == 0:
            y[0] = 0.0
            y[1:] = x[: n - 1]
        else:
            y[: n - d + 1] = x[d - 1 :]
            y[n - d + 1 :] = x[n - 1]
        return y

    def _ST(self, y: np.ndarray) -> np.ndarray:
        n, d = self.n, self.delta
        x = np.zeros(n)
        if d == 0:
            x[: n - 1] = y[1:]
        else:
            x[d - 1 :] = y[: n - d + 1]
            x[n - 1] += float(np.sum(y[n - d + 1 :]))
        return x

    def _Q(self, v: np.ndarray) -> np.ndarray:  # the simulator's own filter (rcopt.ilc)
        return v if self.a is None else q_filter_with_pole(v, self.a)

    def _QT(self, v: np.ndarray) -> np.ndarray:
        return v if self.a is None else q_filter_with_pole(v, self.a, transpose=True)

    def matvec(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=float).ravel()
        return self._Q(v - self._S(self._H(v)))

    def rmatvec(self, v: np.ndarray) -> np.ndarray:
        u = self._QT(np.asarray(v, dtype=float).ravel())
        return u - self._HT(self._ST(u))


def _validate_ilc(
    Kp: float,
    Kd: float,
    kp: float,
    kd: float,
    sample_time_s: float,
    duration_s: float,
    Delta_s: float,
    q_filter_cutoff_hz: float | None,
) -> tuple[float, float, float, float, float, int, int, float | None]:
    Kp_ = check_scalar("Kp", Kp)
    Kd_ = check_scalar("Kd", Kd)
    kp_ = check_scalar("kp", kp)
    kd_ = check_scalar("kd", kd)
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    T = check_scalar("duration_s", duration_s, positive=True)
    D = check_scalar("Delta_s", Delta_s, nonnegative=True)
    n = int(round(T / h))
    if n < 2 or abs(n * h - T) > 1e-9 * max(T, 1.0):
        raise InputError(
            f"duration_s = {T!r} is not a whole number of samples of sample_time_s = {h!r}; "
            "expected T = N h with N >= 2."
        )
    delta = int(round(D / h))
    if abs(delta * h - D) > 1e-9 * max(D, h):
        raise InputError(
            f"Delta_s = {D!r} is not a whole number of samples of sample_time_s = {h!r}; "
            "expected Delta = delta h (the learning law shifts by whole samples)."
        )
    if delta >= n:
        raise InputError(f"Delta_s = {D!r} is not shorter than the trial (T = {T!r} s).")
    a = None if q_filter_cutoff_hz is None else q_filter_pole(q_filter_cutoff_hz, h)
    return Kp_, Kd_, kp_, kd_, h, n, delta, a


def lifted_ilc_operator(
    Kp: float,
    Kd: float,
    kp: float,
    kd: float,
    *,
    sample_time_s: float,
    duration_s: float,
    Delta_s: float,
    q_filter_cutoff_hz: float | None = None,
) -> LinearOperator:
    """``Q (I - S_Delta H)`` of one joint as a :class:`scipy.sparse.linalg.LinearOperator`.

    ``H = kp G_e + kd G_v`` (formulation.md §3); matvec and rmatvec cost O(N log N) (FFT Toeplitz
    product, O(N) shift and recursive Q-filter), so no N x N matrix is formed.

    Parameters
    ----------
    Kp, Kd : float
        Feedback gains, 1/s^2 and 1/s.
    kp, kd : float
        Learning gains of the scaled law, 1/s^2 and 1/s.
    sample_time_s : float
        h, s.
    duration_s : float
        T = N h, s.
    Delta_s : float
        Time shift Delta = delta h, s.
    q_filter_cutoff_hz : float, optional
        Cutoff of the zero-phase Q-filter of :func:`rcopt.ilc.q_filter`, Hz (None: Q = I).

    Returns
    -------
    scipy.sparse.linalg.LinearOperator, shape (N, N)

    Examples
    --------
    >>> import numpy as np
    >>> X = lifted_ilc_operator(100, 20, 100, 20, sample_time_s=1e-3, duration_s=0.1,
    ...                         Delta_s=1e-3)
    >>> X.shape, bool(np.isclose((X @ np.eye(100)[:, 0])[0], 1 - 0.02005, atol=2e-4))
    ((100, 100), True)
    """
    Kp_, Kd_, kp_, kd_, h, n, delta, a = _validate_ilc(
        Kp, Kd, kp, kd, sample_time_s, duration_s, Delta_s, q_filter_cutoff_hz
    )
    ge, gv = ilc_markov_parameters(Kp_, Kd_, h, n)
    op = _Lifted(kp_ * ge + kd_ * gv, delta, a)
    return LinearOperator((n, n), matvec=op.matvec, rmatvec=op.rmatvec, dtype=float)


def lifted_ilc_matrix(
    Kp: float,
    Kd: float,
    kp: float,
    kd: float,
    *,
    sample_time_s: float,
    duration_s: float,
    Delta_s: float,
    q_filter_cutoff_hz: float | None = None,
) -> np.ndarray:
    """Dense ``Q (I - S_Delta H)``, shape (N, N): a reference for tests and small N only.

    Built entry by entry from the definitions (Toeplitz ``G_e``, ``G_v``, an explicit shift
    matrix and :func:`rcopt.ilc.q_filter_matrix`), independently of the FFT operator.
    """
    from scipy.linalg import toeplitz

    from rcopt.ilc import q_filter_matrix

    Kp_, Kd_, kp_, kd_, h, n, delta, a = _validate_ilc(
        Kp, Kd, kp, kd, sample_time_s, duration_s, Delta_s, q_filter_cutoff_hz
    )
    ge, gv = ilc_markov_parameters(Kp_, Kd_, h, n)
    H = np.tril(toeplitz(kp_ * ge + kd_ * gv))
    S = np.zeros((n, n))
    for t in range(n):
        j = t + delta - 1
        if j >= 0:
            S[t, min(j, n - 1)] = 1.0
    X = np.eye(n) - S @ H
    if q_filter_cutoff_hz is not None:
        X = q_filter_matrix(n, q_filter_cutoff_hz, h) @ X
    return X


def ilc_frequency_condition(
    Kp: float,
    Kd: float,
    kp: float,
    kd: float,
    *,
    sample_time_s: float,
    Delta_s: float,
    q_filter_cutoff_hz: float | None = None,
    omega_rad_s: np.ndarray | None = None,
    settings: IlcAnalysisSettings | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    r"""Frequency-domain ILC condition ``|Q(e^{jwh})| |1 - e^{jw Delta} H(e^{jwh})|``.

    .. math::

        H(z) = (k_p C_e + k_d C_v)(zI - A_d)^{-1} B_d, \qquad
        |Q(e^{j\omega h})| = \frac{(1-a)^2}{1 - 2a\cos\omega h + a^2},

    the exact ZOH transfer function of ``e'' + Kd e' + Kp e = w`` with the learning gains,
    and the forward-backward first-order low-pass of :func:`rcopt.ilc.q_filter`
    (``a = exp(-2 pi f_c h)``; 1 without a filter). Away from the horizon's ends the lifted
    operator acts as this symbol; the Q-filter's row normalisation only changes the rows within
    a few time constants ``1 / (1 - a)`` samples of either end, where the forward or backward
    pass has not settled: those rows are rescaled to unit DC gain, so there Q smooths less.

    Parameters
    ----------
    Kp, Kd, kp, kd : float
        Feedback (1/s^2, 1/s) and learning gains.
    sample_time_s : float
        h, s.
    Delta_s : float
        Time shift, s.
    q_filter_cutoff_hz : float, optional
        Q-filter cutoff, Hz.
    omega_rad_s : array_like, optional
        Frequencies, rad/s; default about 4000 points, log-spaced from 0.1 rad/s and linear,
        up to the Nyquist frequency pi / h (:class:`IlcAnalysisSettings`).
    settings : IlcAnalysisSettings, optional
        The default frequency grid (``frequency_*``); default ``IlcAnalysisSettings()``.

    Returns
    -------
    omega_rad_s : numpy.ndarray, shape (F,)
    condition : numpy.ndarray, shape (F,)
        ``|Q| |1 - e^{jw Delta} H|`` (dimensionless); monotonic convergence for long
        horizons needs its supremum below 1.

    Examples
    --------
    >>> w, c = ilc_frequency_condition(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=1e-3)
    >>> bool(c.max() < 1.0)
    True
    """
    kp_ = check_scalar("kp", kp)
    kd_ = check_scalar("kd", kd)
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    D = check_scalar("Delta_s", Delta_s, nonnegative=True)
    nyq = math.pi / h
    if omega_rad_s is None:
        cfg = _DEFAULT_SETTINGS if settings is None else settings
        w = np.unique(
            np.concatenate([
                np.geomspace(cfg.frequency_min_rad_s, nyq, cfg.frequency_log_points),
                np.linspace(0.0, nyq, cfg.frequency_linear_points),
            ])
        )
    else:
        w = check_vector("omega_rad_s", omega_rad_s, nonnegative=True)
    big = np.zeros((3, 3))
    big[:2, :2] = [[0.0, 1.0], [-check_scalar("Kp", Kp), -check_scalar("Kd", Kd)]]
    big[1, 2] = 1.0
    E = expm(big * h)
    Ad, Bd = E[:2, :2], E[:2, 2]
    z = np.exp(1j * w * h)
    # (zI - A_d)^{-1} B_d for a 2x2 A_d, vectorised over z (Cramer's rule)
    a11, a12, a21, a22 = Ad[0, 0], Ad[0, 1], Ad[1, 0], Ad[1, 1]
    det = (z - a11) * (z - a22) - a12 * a21
    x1 = ((z - a22) * Bd[0] + a12 * Bd[1]) / det
    x2 = (a21 * Bd[0] + (z - a11) * Bd[1]) / det
    Hz = kp_ * x1 + kd_ * x2
    # [1] Eq. (18) / formulation.md §3: sup_w |Q| |1 - e^{jw Delta} H(e^{jwh})| < 1.
    cond = np.abs(1.0 - np.exp(1j * w * D) * Hz)
    if q_filter_cutoff_hz is not None:
        a = q_filter_pole(q_filter_cutoff_hz, h)
        cond = cond * (1.0 - a) ** 2 / (1.0 - 2.0 * a * np.cos(w * h) + a * a)
    return w, cond


_UNIT_ROUNDOFF = float(np.finfo(float).eps) / 2.0


def _gamma(k: int) -> float:
    """Higham's ``gamma_k = k u / (1 - k u)``."""
    return k * _UNIT_ROUNDOFF / (1.0 - k * _UNIT_ROUNDOFF)


@dataclass(frozen=True)
class _TTBand:
    """``T_L T_L^T`` in LAPACK's upper band storage, kept in three parts (see :func:`_tt_band`).

    Columns ``[0, J)``: ``head``; ``[J, r0)``: every column is ``const``; ``[r0, N)``: ``tail``
    (the held rows and the rows within the band of them; empty for delta < 2).
    """

    head: np.ndarray
    const: np.ndarray
    r0: int
    tail: np.ndarray
    W: int
    err: float

    def fill(
        self, out: np.ndarray, sign: float = 1.0, lo: int = 0, rows: slice = slice(None)
    ) -> np.ndarray:
        """Write ``sign T T^T`` (exact: sign is +1 or -1), its band rows ``rows`` and columns
        ``lo .. lo + out.shape[1] - 1``, into ``out``."""
        hi = lo + out.shape[1]
        J, r0 = self.head.shape[1], self.r0
        a, b = lo, min(hi, J)
        if a < b:
            np.multiply(self.head[rows, a:b], sign, out=out[:, a - lo : b - lo])
        a, b = max(lo, J), min(hi, r0)
        if a < b:
            out[:, a - lo : b - lo] = (sign * self.const[rows])[:, None]
        a, b = max(lo, r0), hi
        if a < b:
            np.multiply(self.tail[rows, a - r0 : b - r0], sign, out=out[:, a - lo : b - lo])
        return out

    def abs_max(self, rows: slice) -> float:
        """``max |T T^T|`` over the band rows ``rows``."""
        return max(
            float(np.max(np.abs(x[rows]), initial=0.0)) for x in (self.head, self.const, self.tail)
        )


def _tt_parts(hcol: np.ndarray, delta: int, L: int) -> _TTBand:
    """The parts of ``T_L T_L^T`` of :func:`_tt_band` (no N x W array is formed here)."""
    n = hcol.size
    d = delta
    m_lo = -(max(d, 1) - 1)
    m_hi = max(0, L - d)
    tau = np.zeros(m_hi - m_lo + 1)
    tau[-m_lo] = 1.0
    q = np.arange(tau.size) + m_lo + d - 1  # lag of H in tau(m)
    ok = (q >= 0) & (q < L)
    tau[ok] -= hcol[q[ok]]
    M = tau.size
    W = M - 1 if d < 2 else max(M - 1, L - 1 - m_lo)
    W = max(1, min(W, n - 1))
    K = min(W, M - 1)  # rows W - l, l > K, of the band are zero
    # column j, row W - l (l <= K, j >= l): pr_l[min(j - l - m_lo, M - l - 1)]; from column
    # J = max(K, M - 1 + m_lo) on, every entry is its prefix sum's last value pr_l[M - l - 1].
    R = min(n, W + d) if d >= 2 else 0
    r0 = n - R
    J = min(n, max(K, M - 1 + m_lo))
    Jh = min(J, r0)  # where the held rows' region starts before J, the head stops there
    head = np.zeros((W + 1, Jh))
    const = np.zeros(W + 1)
    tail = np.zeros((W + 1, R))
    j_all = np.arange(n)
    for ell in range(K + 1):
        pr = np.cumsum(tau[ell:] * tau[: M - ell])
        const[W - ell] = pr[-1]
        top = np.minimum(j_all[: max(0, Jh - ell)] - m_lo, M - ell - 1)
        head[W - ell, ell:Jh] = pr[top]
        if R:  # columns r0 .. N-1, as everywhere; the held rows' pairs are redone below
            j = j_all[max(r0, ell) :]
            tail[W - ell, j - r0] = pr[np.minimum(j - ell - m_lo, M - ell - 1)]
    err = _gamma(M + 2) * float(tau @ tau)
    if d >= 2:  # held rows: e_t - (row N-1 of H_L); redo every pair within the last R rows
        c0 = max(0, r0 - M)
        rows = np.zeros((R, n - c0))
        for t in range(r0, n):
            if t + d - 1 <= n - 1:
                k = np.arange(max(0, t - m_hi), min(n, t - m_lo + 1))
                rows[t - r0, k - c0] = tau[t - k - m_lo]
            else:
                k = np.arange(max(0, n - L), n)
                rows[t - r0, k - c0] = -hcol[n - 1 - k]
                rows[t - r0, t - c0] += 1.0
        G = rows @ rows.T
        for ell in range(min(W, R - 1) + 1):
            tail[W - ell, ell:] = np.diagonal(G, -ell)
        err = max(err, _gamma(rows.shape[1] + 2) * float(np.max(np.einsum("ij,ij->i", rows, rows))))
    return _TTBand(head=head, const=const, r0=r0, tail=tail, W=W, err=err)


def _tt_band(hcol: np.ndarray, delta: int, L: int) -> tuple[np.ndarray, int, float]:
    """``T_L T_L^T`` in LAPACK's upper band storage, ``T_L = I - S_Delta H_L``.

    ``H_L`` keeps the Markov parameters of lags below ``L``. Every row of ``T_L`` but the held
    rows (``t > N - delta``) is ``tau(t - k)``, cut only by ``k >= 0``, with
    ``tau(m) = [m = 0] - h_L[m + delta - 1]``; so ``(T T^T)[j + l, j]`` is a prefix sum of the
    lag-l autocorrelation of ``tau``, the whole sum once the prefix covers ``tau``: away from
    the start every column of the band is the same vector (written by broadcasting, not entry by
    entry). The last rows (the held ones and every row within the band of them) are multiplied
    out explicitly. Returns the band (Fortran order, so that LAPACK factorises it in place), its
    width W and a bound of the rounding error of each entry.
    """
    parts = _tt_parts(hcol, delta, L)
    ab = parts.fill(np.empty((parts.W + 1, hcol.size), order="F"))
    return ab, parts.W, parts.err


def _kk_diagonals(a: float | None, n: int) -> tuple[np.ndarray, float, float]:
    """The three upper diagonals of ``K K^T``, ``K = Q^-1 = P^-1 D`` (see :func:`_kk_band`).

    Returns an array of shape (3, N) laid out as the last three rows of LAPACK's upper band
    storage (row 0: the second superdiagonal, entries from column 2; row 1: the first, from
    column 1; row 2: the diagonal), ``s_K`` and the bound of ``||Q||_2``.
    """
    kk3 = np.zeros((3, n))
    if a is None:
        kk3[2] = 1.0
        return kk3, 1.0, 1.0
    c = 1.0 / (1.0 - a) ** 2
    dg = np.full(n, c * (1.0 + a * a))
    dg[0] = c
    off = np.full(n - 1, -c * a)  # P^-1[i, i+1]
    s = q_filter_with_pole(np.ones(n), a, transpose=True)  # Q^T 1 (column sums)
    scale = _q_scale(n, a)
    s2 = scale * scale
    # (P^-1 D^2 P^-1)[i, j] = sum_k P^-1[i, k] s2[k] P^-1[k, j], |i - j| <= 2
    main = dg * dg * s2
    main[1:] += off * off * s2[:-1]
    main[:-1] += off * off * s2[1:]
    sup1 = dg[:-1] * off * s2[:-1] + off * dg[1:] * s2[1:]
    sup2 = off[:-1] * off[1:] * s2[1:-1]
    kk3[2] = main
    kk3[1, 1:] = sup1
    kk3[0, 2:] = sup2
    row_sums = q_filter_with_pole(np.ones(n), a)
    qnorm = math.sqrt(float(np.max(s)) * float(np.max(row_sums))) * (1.0 + 1e-12)
    return kk3, float(np.min(scale)), qnorm


def _kk_band(a: float | None, n: int, W: int) -> tuple[np.ndarray, float, float]:
    """``K K^T`` with ``K = Q^-1 = P^-1 D`` (upper band storage of width W, ``W >= 2``).

    ``Q = D^-1 F^T F`` with ``F = (1 - a) B^-1`` (B: 1 on the diagonal, -a below), so
    ``P^-1 = (F^T F)^-1 = B B^T / (1 - a)^2`` is tridiagonal and ``K K^T = P^-1 D^2 P^-1``
    pentadiagonal. Returns the band, ``s_K``, a lower bound of the least singular value of K
    (``||P|| <= ||F||^2 <= 1``, so ``sigma_min(K) >= min_i D_ii``; 1 without Q), and the norm of
    Q bound ``sqrt(||Q||_1 ||Q||_inf)`` (Q is entrywise nonnegative).
    """
    kk3, s_k, qnorm = _kk_diagonals(a, n)
    ab = np.zeros((W + 1, n))
    ab[W - 2 :] = kk3
    return ab, s_k, qnorm


def _q_scale(n: int, a: float) -> np.ndarray:
    """``D = diag(F^T F 1)``: the row normalisation of :func:`rcopt.ilc.q_filter_with_pole`."""
    from scipy.signal import lfilter

    b, den = [1.0 - a], [1.0, -a]
    y = lfilter(b, den, np.ones(n))
    return lfilter(b, den, y[::-1])[::-1]


#: Columns of the leading and trailing principal blocks whose banded Cholesky is tried before the
#: whole band's (or three band widths, if more); used where the horizon is four blocks or longer.
_BLOCK_COLUMNS = 2000


def _a_columns(
    parts: _TTBand, kk3: np.ndarray, ss: float, lo: int, hi: int, out: np.ndarray | None = None
) -> np.ndarray:
    """Columns ``[lo, hi)`` of the band of ``A = ss K K^T - T T^T`` (Fortran order).

    Entry by entry the numbers of the whole band: ``-T T^T`` and, in the last three rows,
    ``fl(ss K K^T) - T T^T``. Band entries of the first columns that reach above row ``lo``
    are dropped (zero): the band of the principal block ``[lo, hi)``.
    """
    W = parts.W
    B = np.empty((W + 1, hi - lo), order="F") if out is None else out
    parts.fill(B, -1.0, lo)
    B[W - 2 :] = ss * kk3[:, lo:hi] + B[W - 2 :]  # x - y == x + (-y) exactly
    for ell in range(1, min(W, hi - lo) + 1):
        B[W - ell, :ell] = 0.0  # zero already where lo = 0 (outside the matrix)
    return B


def _factor(B: np.ndarray) -> np.ndarray | None:
    """LAPACK's banded Cholesky of ``B`` in place; None where it fails (not positive definite)."""
    try:
        return cholesky_banded(B, lower=False, overwrite_ab=True, check_finite=False)
    except LinAlgError:
        return None


#: Columns after which the banded Cholesky's Schur complement has settled in the Toeplitz
#: interior (measured for the painting gains, 20 Hz Q-filter, 632 lags: successive factor
#: columns differ by about 1e-13 of entries of about 100 from column 3000 on).
_SETTLE_COLUMNS = 3000
#: Columns of the interior block whose one factorisation stands for all its repetitions.
_REPEAT_COLUMNS = 2000
#: The repeated block starts from the settled Schur complement minus this times its largest
#: diagonal entry (on the diagonal), so that the block ends above where it started.
_SCHUR_MARGIN = 1e-11
#: The three factorisations are tried where their columns are at most this share of N.
_REPEAT_MAX_SHARE = 0.6


def _row_sums_of_gram(R: np.ndarray) -> np.ndarray:
    """``|R|^T (|R| 1)``: the row sums of ``|R^T| |R|`` for an upper band factor (destroys R)."""
    W = R.shape[0] - 1
    np.abs(R, out=R)
    return dtbmv(W, R, dtbmv(W, R, np.ones(R.shape[1])), trans=1)


def _set_corner(ab: np.ndarray, M: np.ndarray, c0: int, *, zero_above: bool) -> None:
    """Write the symmetric W x W ``M`` as the principal block at column ``c0`` of band ``ab``."""
    W = ab.shape[0] - 1
    for ell in range(W):
        ab[W - ell, c0 + ell : c0 + W] = np.diagonal(M, ell)
        if zero_above and ell:
            ab[W - ell, c0 : c0 + ell] = 0.0
    if zero_above:
        ab[0, c0 : c0 + W] = 0.0


def _repeated_block_test(parts: _TTBand, kk3: np.ndarray, ss: float, m: int) -> float | None:
    r"""Positive semidefiniteness of ``A = ss K K^T - T T^T`` from three small factorisations.

    Away from both ends every column of the band of the computed ``A`` is the same vector: the
    matrix is Toeplitz there (``T_W`` its W x W principal block). Split the horizon into a head
    ``[0, h)``, ``k`` blocks of ``P + W`` columns that overlap their neighbours in W columns,
    all inside the Toeplitz part, and a tail ``[c, N)``, and write
    ``fl(A) = A_h + sum_k B_k + A_t - sum_j eps_j`` with the principal blocks of ``fl(A)``
    whose overlaps are shared out: the block after a junction keeps ``S`` there, the one before
    it ``fl(T_W - S)`` (``eps_j`` the rounding of that difference). Then

    * ``A_h``: the Cholesky factor of the leading block ``[0, h)`` (its last W columns ``R_22``)
      gives ``A_h = R_h'^T R_h' + (R_22^T R_22 - S) - E_h``, and ``S = fl(R_22^T R_22) - eta I``
      makes the middle term ``>= -D`` (the rounding of the product);
    * every ``B_k`` is the same matrix: one factorisation (``S`` at the top, ``fl(T_W - S)`` at
      the bottom; it succeeds when the Schur complement after ``P`` columns is above ``S``,
      which the margin ``eta`` leaves room for);
    * ``A_t``: the factorisation of the trailing block with ``S`` at its top.

    Each factorisation satisfies ``R^T R = B + E``, ``|E| <= gamma_{W+1} |R^T| |R|``
    (Higham, Thm 10.3), so ``fl(A) >= -e I`` with ``e`` the largest row sum of
    ``gamma_{W+2} sum_b |R_b^T| |R_b|`` over the blocks (two of them on each overlap), plus
    ``||D||`` and ``||eps||``. Returns ``e``, or None where the interior is too short or a
    factorisation fails (then the whole band is factorised: nothing is concluded here).
    """
    W = parts.W
    n = kk3.shape[1]
    P = max(_REPEAT_COLUMNS, W)
    # the Toeplitz part of fl(A): T T^T's constant columns and K K^T's constant ones
    mid = n // 2
    same = np.all(kk3 == kk3[:, mid : mid + 1], axis=0)
    k_lo = int(np.flatnonzero(~same[:mid])[-1]) + 1 if not same[:mid].all() else 0
    k_hi = mid + (int(np.flatnonzero(~same[mid:])[0]) if not same[mid:].all() else n - mid)
    t0, t1 = max(parts.head.shape[1], k_lo), min(parts.r0, k_hi)
    h = t0 + _SETTLE_COLUMNS + W
    s0 = h - W
    k = (t1 - W - s0 - W) // P  # blocks; the tail keeps at least W Toeplitz columns
    if k < 1 or s0 < t0:
        return None
    c = s0 + k * P
    if h + (P + W) + (n - c) > _REPEAT_MAX_SHARE * n:
        return None
    # the head: the leading block, and the Schur complement of its first h - W columns
    Rh = _factor(_a_columns(parts, kk3, ss, 0, h))
    if Rh is None:
        return None
    R22 = np.zeros((W, W))
    for ell in range(W):
        R22[np.arange(W - ell), np.arange(ell, W)] = Rh[W - ell, h - W + ell :]
    G = R22.T @ R22
    absR22 = np.abs(R22)
    d_norm = _gamma(W + 2) * float(np.max(absR22.T @ (absR22 @ np.ones(W)))) * (1.0 + 1e-9)
    g_max = float(np.max(np.diag(G)))
    eta = _SCHUR_MARGIN * g_max
    S = G.copy()
    S[np.diag_indices(W)] -= eta
    # R_22^T R_22 - S = (R_22^T R_22 - fl(G)) + (fl(G) - S) >= (-d_norm + eta - 2 u g_max) I:
    # the margin covers the product's rounding (else the rest is added to the bound)
    d_extra = max(0.0, d_norm - (eta - 2.0 * _UNIT_ROUNDOFF * g_max))
    # T_W and the bottom corner fl(T_W - S)
    colA = parts.fill(np.empty((W + 1, 1), order="F"), -1.0, t0)[:, 0]  # a whole column
    colA[W - 2 :] = ss * kk3[:, t0] + colA[W - 2 :]
    TW = np.zeros((W, W))
    for ell in range(W):
        TW[np.arange(W - ell), np.arange(ell, W)] = colA[W - ell]
    TW = TW + np.triu(TW, 1).T
    C = TW - S
    eps_norm = _UNIT_ROUNDOFF * (1.0 + 1e-9) * float(np.max(np.abs(C).sum(axis=1))) * 2.0
    # one interior block: columns s0 .. s0 + P + W - 1 of fl(A), S at the top, C at the bottom
    B = _a_columns(parts, kk3, ss, s0, s0 + P + W)
    _set_corner(B, S, 0, zero_above=True)
    _set_corner(B, C, P, zero_above=False)
    RB = _factor(B)
    if RB is None:
        return None
    # the tail: columns c .. N-1 of fl(A), S at the top
    Tb = _a_columns(parts, kk3, ss, c, n)
    _set_corner(Tb, S, 0, zero_above=True)
    Rt = _factor(Tb)
    if Rt is None:
        return None
    vh = _row_sums_of_gram(Rh)
    vb = _row_sums_of_gram(RB)
    vt = _row_sums_of_gram(Rt)
    worst = max(
        float(vh[: h - W].max()),
        float((vh[h - W :] + vb[:W]).max()),  # head / first block
        float(vb[W:P].max()),
        float((vb[P:] + vb[:W]).max()) if k >= 2 else 0.0,  # block / block
        float((vb[P:] + vt[:W]).max()),  # last block / tail
        float(vt[W:].max(initial=0.0)),
    )
    return _gamma(W + 2) * worst * (1.0 + 1e-9) + d_extra + eps_norm


def _abs_sums(R: np.ndarray) -> tuple[float, float]:
    """``||R||_1`` and ``||R||_inf`` of an upper band factor (LAPACK storage, Fortran order).

    Overwrites ``R`` with ``|R|`` (no N x W temporary). Column ``j`` of the storage holds
    ``R[j - W .. j, j]``, so ``||R||_1`` is its largest column sum; the row sums are
    ``|R| 1``, BLAS ``dtbmv`` on the band.
    """
    W = R.shape[0] - 1
    np.abs(R, out=R)
    col_max = float(R.sum(axis=0).max())
    row_max = float(dtbmv(W, R, np.ones(R.shape[1])).max())
    return col_max, row_max


def _lifted_upper_bound(
    hcol: np.ndarray, delta: int, a: float | None, lower: float, settings: IlcAnalysisSettings
) -> tuple[float, str]:
    """A proven upper bound of ``||Q (I - S_Delta H)||_2`` (docs/stability.md §2).

    ``H = H_L + H_tail`` with ``H_L`` the lags below ``L``: ``||Q S H_tail|| <= ||Q|| ||S||
    sum_{k >= L} |h_k|``. For ``X_L = Q (I - S H_L) = K^-1 T_L`` (``K = Q^-1`` tridiagonal times
    diagonal), ``||X_L|| <= sigma`` iff ``sigma^2 K K^T - T_L T_L^T`` is positive
    semidefinite, a banded matrix whose Cholesky factorisation (LAPACK ``pbtrf``) is the test;
    its rounding is bounded a posteriori. On long horizons a sigma is first tried on the
    leading and the trailing principal block (``_BLOCK_COLUMNS`` columns each): where either
    is not positive definite, neither is the whole matrix, and the whole band is not factorised
    (the try at the Lanczos value usually fails at the last pivot); a sigma that passes is
    then proven by three small factorisations where the Toeplitz interior has settled
    (:func:`_repeated_block_test`), else by the whole band's. BLAS runs on one thread here
    (:class:`_SingleThreadedBlas`). Returns (bound, how).
    """
    with _SingleThreadedBlas():
        return _banded_bound(hcol, delta, a, lower, settings)


def _banded_bound(
    hcol: np.ndarray, delta: int, a: float | None, lower: float, settings: IlcAnalysisSettings
) -> tuple[float, str]:
    """:func:`_lifted_upper_bound`'s work (BLAS threads as the caller set them)."""
    n = hcol.size
    absh = np.abs(hcol)
    tails = np.concatenate([np.cumsum(absh[::-1])[::-1], [0.0]])  # tails[L] = sum_{k>=L}|h_k|
    kk3, s_k, qnorm = _kk_diagonals(a, n)
    snorm = math.sqrt(max(delta, 1))
    budget = min(max(0.25 * (1.0 - lower), settings.bound_min_tail), settings.bound_max_tail)
    factor = qnorm * snorm
    ok = np.nonzero(factor * tails * (1.0 + 1e-12) <= budget)[0]
    L = int(ok[0]) if ok.size else n
    L = max(2, min(L, settings.bound_max_lags, n))
    tail = factor * float(tails[L]) * (1.0 + 1e-9)

    parts = _tt_parts(hcol, delta, L)
    W, err_t = max(parts.W, 2), parts.err
    if parts.W < 2:  # a band of width 2 at least: K K^T is pentadiagonal
        pad = np.zeros((2 - parts.W, 1))
        parts = dataclasses.replace(
            parts,
            head=np.vstack([np.repeat(pad, parts.head.shape[1], 1), parts.head]),
            const=np.concatenate([pad[:, 0], parts.const]),
            tail=np.vstack([np.repeat(pad, parts.tail.shape[1], 1), parts.tail]),
            W=W,
        )
    kk_max = float(np.max(np.abs(kk3)))
    tt_max = parts.abs_max(slice(0, W - 2))  # rows of A without K K^T: max |A| there
    tt3 = parts.fill(np.empty((3, n)), 1.0, 0, slice(W - 2, None))
    m = max(_BLOCK_COLUMNS, 3 * (W + 1))
    m = m if n >= 4 * m else 0
    A: np.ndarray | None = None
    # ||X_L|| <= ||X|| + tail: first the Lanczos value itself, then up to lower + tail and above
    first = lower * (1.0 + settings.bound_first_step)
    top = (lower + tail) * (1.0 + settings.bound_first_step)
    trials = [first, max(first, lower + 0.25 * tail), max(first, top), top * 1.003, top * 1.03]
    trials += [trials[-1] * 1.03 ** k for k in range(1, max(0, settings.bound_attempts - 5) + 1)]
    sig = first
    for sig in trials[: settings.bound_attempts]:
        ss = sig * sig
        # a principal block that is not positive definite rejects sig (so would the whole band)
        if m and (
            _factor(_a_columns(parts, kk3, ss, n - m, n)) is None
            or _factor(_a_columns(parts, kk3, ss, 0, m)) is None
        ):
            continue
        # max |A| (rounding of forming A): the rows without K K^T are -T T^T
        a_max = max(tt_max, float(np.max(np.abs(ss * kk3 - tt3))))
        err_a = (2 * W + 1) * (
            err_t + _gamma(8) * sig * sig * kk_max + _UNIT_ROUNDOFF * a_max
        )
        if m:
            err_c = _repeated_block_test(parts, kk3, ss, m)
            if err_c is not None:  # positive semidefinite up to err_c: proven
                e = err_c + err_a
                hi_l = math.sqrt(sig * sig + e / (s_k * s_k))
                return hi_l + tail, (
                    f"banded Cholesky, repeated interior block (lags < {L}, band {W}; "
                    f"tail {tail:.1e}, rounding {e / (s_k * s_k):.1e})"
                )
        if A is None:
            A = np.empty((W + 1, n), order="F")
        R = _factor(_a_columns(parts, kk3, ss, 0, n, out=A))  # in place
        if R is None:
            continue
        col_max, row_max = _abs_sums(R)  # ||R||_1 (R upper: column j holds R[j - W .. j, j])
        err_r = _gamma(W + 2) * col_max * row_max * (1.0 + 1e-9)
        e = err_r + err_a
        hi_l = math.sqrt(sig * sig + e / (s_k * s_k))
        return hi_l + tail, (
            f"banded Cholesky (lags < {L}, band {W}; tail {tail:.1e}, "
            f"rounding {e / (s_k * s_k):.1e})"
        )
    return math.inf, f"banded Cholesky test failed up to {sig:.4f}"


def _lanczos_norm(
    op: _Lifted,
    *,
    seed: int,
    omega_h: float | None = None,
    tol: float,
    max_steps: int,
) -> tuple[float, int, float]:
    """||X||_2 by Lanczos on X^T X with full reorthogonalisation (Ritz value, a lower bound).

    Returns (norm, steps, last relative change). Clustered top singular values (the Toeplitz
    case) are fine here: the Ritz value converges fast even when the Ritz vector does not.
    ``omega_h``: start from a Hann-windowed sinusoid at this normalised frequency (where the
    symbol peaks), plus a little noise; for a Toeplitz matrix that is close to the top singular
    vector, so far fewer steps are needed.
    """
    with _SingleThreadedBlas():
        return _lanczos_steps(op, seed=seed, omega_h=omega_h, tol=tol, max_steps=max_steps)


def _lanczos_steps(
    op: _Lifted, *, seed: int, omega_h: float | None, tol: float, max_steps: int
) -> tuple[float, int, float]:
    """:func:`_lanczos_norm`'s iteration (BLAS threads as the caller set them)."""
    n = op.n
    rng = np.random.default_rng(seed)
    m_max = min(n, max_steps)
    # Krylov basis grown in blocks of 32 rows: the usual 20-60 steps need a few MB, not the
    # (max_steps + 1) x N array (96 MB at N = 40 000).
    V = np.empty((min(m_max + 1, 32), n))
    v = rng.standard_normal(n)
    if omega_h is not None:
        t = np.arange(n)
        v = np.sqrt(n) * np.hanning(n) * np.cos(omega_h * t) + 1e-2 * v
    V[0] = v / _norm(v)
    alpha: list[float] = []
    beta: list[float] = []
    prev, change, theta = 0.0, math.inf, 0.0
    k = 0
    for k in range(m_max):
        w = op.rmatvec(op.matvec(V[k]))
        a = float(np.einsum("i,i->", V[k], w))
        _cgs2(V[: k + 1], w)  # full reorthogonalisation, twice is enough
        b = _norm(w)
        alpha.append(a)
        beta.append(b)
        if (k + 1) % 10 == 0 or b < 1e-12 or k + 1 == m_max:
            T = np.diag(alpha) + np.diag(beta[:-1], 1) + np.diag(beta[:-1], -1)
            theta = float(np.linalg.eigvalsh(T)[-1])
            change = abs(theta - prev) / max(theta, 1e-300)
            if change < tol or b < 1e-12:
                break
            prev = theta
        if k + 1 == V.shape[0]:
            V = np.concatenate([V, np.empty((min(m_max + 1, 2 * V.shape[0]) - V.shape[0], n))])
        V[k + 1] = w / b
    return math.sqrt(max(theta, 0.0)), k + 1, change


def _arnoldi_rho(op: _Lifted, *, seed: int, steps: int) -> float:
    """Largest |Ritz value| of an Arnoldi process: an estimate of rho, not a bound.

    Gram-Schmidt in numpy's own loops, twice, as always: the estimate of an unconverged
    Arnoldi process on this non-normal matrix moves with the rounding of the projections (a
    fused three-pass version with BLAS was 1.6 times faster at N = 40 000 but moved it by
    1.1e-3 at N = 300 with a 150 Hz Q-filter, 5e-8 at N = 1000, Delta = 2 ms), so it is kept.
    """
    n = op.n
    m = min(n, steps)
    rng = np.random.default_rng(seed)
    V = np.zeros((m + 1, n))
    Hh = np.zeros((m + 1, m))
    v = rng.standard_normal(n)
    V[0] = v / _norm(v)
    for k in range(m):
        w = op.matvec(V[k])
        for _ in range(2):
            c = _dot_rows(V[: k + 1], w)
            w -= _combine_rows(V[: k + 1], c)
            Hh[: k + 1, k] += c
        b = _norm(w)
        Hh[k + 1, k] = b
        if b < 1e-13:
            m = k + 1
            break
        V[k + 1] = w / b
    return float(np.max(np.abs(np.linalg.eigvals(Hh[:m, :m]))))


@dataclass(frozen=True, kw_only=True)
class IlcJointAnalysis:
    """Lifted ILC convergence numbers of one joint (formulation.md §3).

    Attributes
    ----------
    joint : int
        Joint index (0-based).
    Kp, Kd, kp, kd : float
        Feedback and learning gains.
    h1 : float
        ``h[0] = kp g_e[0] + kd g_v[0]`` (about ``kd h + kp h^2 / 2``); for delta = 1 and no
        Q-filter ``rho = |1 - h1|`` and the Arimoto-type condition is ``0 < h1 < 2``.
    rho : float or None
        Spectral radius of ``Q (I - S_Delta H)``; None where it was not computed because it
        cannot change the verdict (``rho <= norm < 1``, see ``rho_reason``).
    rho_method : str
        ``'triangular (exact)'``, ``'arpack'`` (converged Arnoldi eigenvalue),
        ``'arnoldi estimate'`` (largest Ritz value when ARPACK does not converge: an estimate),
        ``'dense'`` or ``'not computed'``.
    norm : float
        ``||Q (I - S_Delta H)||_2``.
    norm_method : str
        ``'lanczos (k steps)'`` (converged Ritz value: a lower bound, accurate to about 1e-7
        relative) or ``'dense'``.
    norm_upper_bound : float or None
        A proven upper bound of the norm. Without a Q-filter and with delta in {0, 1} the matrix
        is a finite section of the Toeplitz operator whose symbol is ``1 - e^{jw Delta} H``, so
        its norm is at most ``frequency_sup`` (up to the frequency grid's resolution).
        Otherwise, where the Lanczos value is below 1, the banded Cholesky bound of
        docs/stability.md §2 (``inf`` if its test failed); None where the Lanczos value is
        not below 1 (then the norm is not below 1 and rho decides). ``method='dense'``: the
        SVD value.
    norm_bound_method : str
        How ``norm_upper_bound`` was found.
    frequency_sup : float
        ``sup_w |Q| |1 - e^{jw Delta} H|`` over the frequency grid.
    frequency_argmax_rad_s : float
        Where the supremum is attained, rad/s.
    verdict : str
        ``'monotonic'`` (norm < 1), ``'asymptotic'`` (rho < 1 <= norm) or ``'not convergent'``.
    reason : str
        The number behind the verdict, in words.
    rho_reason : str
        Why ``rho`` is None (``''`` when it was computed).
    """

    joint: int
    Kp: float
    Kd: float
    kp: float
    kd: float
    h1: float
    rho: float | None
    rho_method: str
    norm: float
    norm_method: str
    norm_upper_bound: float | None
    frequency_sup: float
    frequency_argmax_rad_s: float
    verdict: str
    reason: str
    rho_reason: str = ""
    norm_bound_method: str = ""


@dataclass(frozen=True, kw_only=True)
class IlcAnalysis:
    """Lifted ILC convergence of all joints.

    Attributes
    ----------
    form : str
        The learning law's form (``'scaled'`` is analysed exactly; ``'torque'`` is not).
    analysed : bool
        False when the form is not covered (then ``joints`` is empty).
    sample_time_s, duration_s, Delta_s : float
        h, T and Delta, s.
    n_samples, delta : int
        N = T / h and delta = Delta / h.
    q_filter_cutoff_hz : float or None
        Q-filter cutoff, Hz.
    joints : tuple of IlcJointAnalysis
        Per-joint results.
    omega_rad_s : numpy.ndarray, shape (F,)
        Frequencies of the frequency-domain condition, rad/s.
    condition : numpy.ndarray, shape (n_joints, F)
        ``|Q| |1 - e^{jw Delta} H|`` per joint.
    verdict : str
        The worst joint's verdict (``'not analysed'`` when not analysed).
    convergent : bool
        Every joint converges (monotonic or asymptotic).
    reason : str
        Summary in words.
    elapsed_s : float
        Wall time of the analysis, s.
    settings : IlcAnalysisSettings
        The numerical budgets used.
    """

    form: str
    analysed: bool
    sample_time_s: float
    duration_s: float
    Delta_s: float
    n_samples: int
    delta: int
    q_filter_cutoff_hz: float | None
    joints: tuple[IlcJointAnalysis, ...]
    omega_rad_s: np.ndarray = field(repr=False)
    condition: np.ndarray = field(repr=False)
    verdict: str
    convergent: bool
    reason: str
    elapsed_s: float
    settings: IlcAnalysisSettings = field(default=_DEFAULT_SETTINGS, repr=False)


def _verdict(
    rho: float | None, norm: float, rho_method: str, upper: float | None
) -> tuple[str, str]:
    """Verdict from rho, the Lanczos value ``norm`` (a lower bound) and the proven ``upper``."""
    est = " (Arnoldi estimate)" if rho_method == "arnoldi estimate" else ""
    if upper is not None and upper < 1.0:
        if upper == norm:
            return "monotonic", f"||Q(I - S H)||_2 = {norm:.4f} < 1: monotonic convergence in l2"
        return "monotonic", (
            f"{norm:.4f} <= ||Q(I - S H)||_2 <= {upper:.4f} < 1 (proven upper bound): "
            "monotonic convergence in l2"
        )
    if rho is None:  # never: rho is computed wherever the norm is not proven below 1
        raise RuntimeError(f"rho is needed for the verdict at norm {norm!r} but was skipped")
    if norm < 1.0:
        what = (
            f"monotone convergence not certified: {norm:.4f} <= ||Q(I - S H)||_2 <= "
            f"{upper:.4f} (upper bound)"
            if upper is not None
            else f"monotone convergence not certified: ||Q(I - S H)||_2 >= {norm:.4f}, "
            "no upper bound"
        )
        if rho < 1.0:
            return "asymptotic", f"rho = {rho:.4f}{est} < 1; {what}"
        return "not convergent", f"rho = {rho:.4f}{est} >= 1: the iteration does not converge"
    if rho < 1.0:
        return "asymptotic", (
            f"rho = {rho:.4f}{est} < 1 <= ||Q(I - S H)||_2 = {norm:.4f}: asymptotic convergence, "
            "with possible transient growth"
        )
    return "not convergent", f"rho = {rho:.4f}{est} >= 1: the iteration does not converge"


def ilc_convergence(
    Kp: Sequence[float] | np.ndarray | float,
    Kd: Sequence[float] | np.ndarray | float,
    kp: Sequence[float] | np.ndarray | float,
    kd: Sequence[float] | np.ndarray | float,
    *,
    sample_time_s: float,
    duration_s: float,
    Delta_s: float,
    q_filter_cutoff_hz: float | None = None,
    form: str = "scaled",
    method: str = "fast",
    seed: int = 0,
    settings: IlcAnalysisSettings | None = None,
) -> IlcAnalysis:
    """Convergence of the anticipatory PD-type learning law from trial to trial (formulation.md §3).

    Per joint, the lifted iteration ``W_{i+1} = Q (I - S_Delta H) W_i + const``, with
    ``H = kp G_e + kd G_v``, converges

    * asymptotically iff ``rho(Q (I - S_Delta H)) < 1``;
    * monotonically in l2 iff ``||Q (I - S_Delta H)||_2 < 1``;

    and for long horizons the second is ``sup_w |Q| |1 - e^{jw Delta} H(e^{jwh})| < 1``
    (:func:`ilc_frequency_condition`).

    The default ``method='fast'`` never forms an N x N matrix: the norm comes from Lanczos on
    ``X^T X`` with O(N log N) matvecs (:func:`lifted_ilc_operator`); rho is exact where the
    matrix is triangular (no Q-filter and delta in {0, 1}: rho = max |diagonal|). Elsewhere rho
    is computed only where it decides the verdict, i.e. where the norm is not below 1 (then
    ``rho <= norm < 1`` cannot change it; ``rho`` is None and ``rho_reason`` says so): from
    ARPACK, or an Arnoldi estimate when ARPACK does not converge (the clustered, non-normal
    spectrum of an unfiltered shift delta >= 2).
    ``method='dense'`` uses numpy's dense eigenvalues and SVD of :func:`lifted_ilc_matrix`
    (small N, for cross-checks).

    Parameters
    ----------
    Kp, Kd : array_like, shape (n_joints,) or scalar
        Feedback gains, 1/s^2 and 1/s.
    kp, kd : array_like, shape (n_joints,) or scalar
        Learning gains (scaled form: 1/s^2 and 1/s).
    sample_time_s : float
        h, s.
    duration_s : float
        Trial length T, s (N = T / h samples).
    Delta_s : float
        Time shift Delta, s (a whole number of samples).
    q_filter_cutoff_hz : float, optional
        Zero-phase Q-filter cutoff, Hz (None: no filter).
    form : {'scaled', 'torque'}
        The learning law. ``'scaled'`` (``u_l = M(q_r) w``) gives the exact, decoupled
        time-invariant map of formulation.md §3 and is analysed; ``'torque'`` makes the map
        depend on ``M^-1(q(t))`` along the trial and is reported as not analysed.
    method : {'fast', 'dense'}
        See above.
    seed : int
        Seed of the Krylov start vectors.
    settings : IlcAnalysisSettings, optional
        Krylov budgets and the frequency grid; default ``IlcAnalysisSettings()``.

    Returns
    -------
    IlcAnalysis

    Examples
    --------
    >>> r = ilc_convergence(100, 20, 100, 20, sample_time_s=1e-3, duration_s=1.0, Delta_s=1e-3)
    >>> r.verdict, round(r.joints[0].norm, 3), round(r.joints[0].rho, 3)
    ('monotonic', 0.99, 0.98)
    """
    t0 = time.perf_counter()
    cfg = _DEFAULT_SETTINGS if settings is None else settings
    form = check_choice("form", form, ("scaled", "torque"))
    method = check_choice("method", method, ("fast", "dense"))
    gains = [np.atleast_1d(np.asarray(g, dtype=float)) for g in (Kp, Kd, kp, kd)]
    n_j = max(g.size for g in gains)
    try:
        Kp_v, Kd_v, kp_v, kd_v = (np.broadcast_to(g, (n_j,)).copy() for g in gains)
    except ValueError as err:
        raise InputError(
            f"gains have sizes {[g.size for g in gains]}; expected one per joint or a scalar."
        ) from err
    _, _, _, _, h, n, delta, a = _validate_ilc(
        Kp_v[0], Kd_v[0], kp_v[0], kd_v[0], sample_time_s, duration_s, Delta_s, q_filter_cutoff_hz
    )
    if form == "torque":
        return IlcAnalysis(
            form=form,
            analysed=False,
            sample_time_s=h,
            duration_s=n * h,
            Delta_s=delta * h,
            n_samples=n,
            delta=delta,
            q_filter_cutoff_hz=q_filter_cutoff_hz,
            joints=(),
            omega_rad_s=np.zeros(0),
            condition=np.zeros((n_j, 0)),
            verdict="not analysed",
            convergent=False,
            reason=(
                "the torque-form learning law u_l += kp e + kd edot acts through M^-1(q(t)), "
                "which changes along the trial and couples the joints; the lifted analysis of "
                "formulation.md §3 is exact for the scaled form u_l = M(q_r) w only"
            ),
            elapsed_s=time.perf_counter() - t0,
            settings=cfg,
        )
    joints: list[IlcJointAnalysis] = []
    conds = []
    omega = np.zeros(0)
    done: dict[tuple[float, ...], IlcJointAnalysis] = {}
    for j in range(n_j):
        key = (float(Kp_v[j]), float(Kd_v[j]), float(kp_v[j]), float(kd_v[j]))
        if key in done:  # same gains as an earlier joint: same lifted operator
            joints.append(dataclasses.replace(done[key], joint=j))
            conds.append(conds[joints.index(done[key])])
            continue
        ge, gv = ilc_markov_parameters(Kp_v[j], Kd_v[j], h, n)
        hcol = kp_v[j] * ge + kd_v[j] * gv
        w, c = ilc_frequency_condition(
            Kp_v[j],
            Kd_v[j],
            kp_v[j],
            kd_v[j],
            sample_time_s=h,
            Delta_s=delta * h,
            q_filter_cutoff_hz=q_filter_cutoff_hz,
            settings=cfg,
        )
        omega = w
        conds.append(c)
        rho: float | None
        rho_reason = ""
        if method == "dense":
            X = lifted_ilc_matrix(
                Kp_v[j],
                Kd_v[j],
                kp_v[j],
                kd_v[j],
                sample_time_s=h,
                duration_s=n * h,
                Delta_s=delta * h,
                q_filter_cutoff_hz=q_filter_cutoff_hz,
            )
            rho = float(np.max(np.abs(np.linalg.eigvals(X))))
            norm = float(np.linalg.norm(X, 2))
            rho_method, norm_method = "dense", "dense"
        else:
            op = _Lifted(hcol, delta, a)
            # Without a Q-filter (a Toeplitz-like matrix) start Lanczos at the symbol's peak.
            w_peak = float(w[int(np.argmax(c))] * h) if a is None else None
            norm, steps, _ = _lanczos_norm(
                op,
                seed=seed + j,
                omega_h=w_peak,
                tol=cfg.lanczos_tol,
                max_steps=cfg.lanczos_max_steps,
            )
            norm_method = f"lanczos ({steps} steps)"
            upper: float | None
            if a is None and delta in (0, 1):
                # Lower triangular: rho is the largest |diagonal entry|; diagonal 1 (delta=0)
                # or 1 - h[0] (delta = 1).
                rho = 1.0 if delta == 0 else abs(1.0 - float(hcol[0]))
                rho_method = "triangular (exact)"
                upper = float(c[int(np.argmax(c))])
                bound_method = "symbol of the Toeplitz section"
            else:
                # Q-filtered or delta >= 2: the Lanczos value is a lower bound only; where it is
                # below 1 the verdict needs a proven upper bound (docs/stability.md §2).
                if norm < 1.0:
                    upper, bound_method = _lifted_upper_bound(hcol, delta, a, norm, cfg)
                else:
                    upper, bound_method = None, "not computed: the lower bound is not below 1"
                if upper is not None and upper < 1.0:
                    # rho <= ||X||_2 < 1: rho cannot change the verdict, so it is not computed
                    # (it was 80 % of the analysis' time, and an unconverged estimate at that).
                    rho, rho_method = None, "not computed"
                    rho_reason = (
                        f"not computed: ||Q(I - S H)||_2 <= {upper:.4f} < 1 (proven) decides "
                        "the verdict (rho <= ||Q(I - S H)||_2)"
                    )
                else:
                    rho, rho_method = _rho_krylov(op, a is None, seed + j, cfg)
        k = int(np.argmax(c))
        toeplitz = a is None and delta in (0, 1)
        if method == "dense":
            upper, bound_method = (
                (float(c[k]), "symbol of the Toeplitz section") if toeplitz else (norm, "dense SVD")
            )
        # Unfiltered delta in {0, 1} and the dense SVD: the verdict reads ``norm`` as it always
        # did (for the former the symbol bound above it is what the certificate reports).
        exact = toeplitz or method == "dense"
        verdict, reason = _verdict(rho, norm, rho_method, norm if exact else upper)
        done[key] = IlcJointAnalysis(
            joint=j,
            Kp=float(Kp_v[j]),
            Kd=float(Kd_v[j]),
            kp=float(kp_v[j]),
            kd=float(kd_v[j]),
            h1=float(hcol[0]),
            rho=rho,
            rho_method=rho_method,
            rho_reason=rho_reason,
            norm=norm,
            norm_method=norm_method,
            norm_upper_bound=upper,
            norm_bound_method=bound_method,
            frequency_sup=float(c[k]),
            frequency_argmax_rad_s=float(w[k]),
            verdict=verdict,
            reason=reason,
        )
        joints.append(done[key])
    worst = max(joints, key=lambda r: VERDICTS.index(r.verdict))
    convergent = all(r.verdict in ("monotonic", "asymptotic") for r in joints)
    return IlcAnalysis(
        form=form,
        analysed=True,
        sample_time_s=h,
        duration_s=n * h,
        Delta_s=delta * h,
        n_samples=n,
        delta=delta,
        q_filter_cutoff_hz=q_filter_cutoff_hz,
        joints=tuple(joints),
        omega_rad_s=omega,
        condition=np.array(conds),
        verdict=worst.verdict,
        convergent=convergent,
        reason=f"joint {worst.joint + 1}: {worst.reason}",
        elapsed_s=time.perf_counter() - t0,
        settings=cfg,
    )


def _rho_krylov(
    op: _Lifted, unfiltered: bool, seed: int, settings: IlcAnalysisSettings
) -> tuple[float, str]:
    """rho by ARPACK, or an Arnoldi estimate where ARPACK cannot converge.

    Called only where rho decides the verdict (the norm is not below 1), so with the full
    budgets ``arpack_maxiter`` and ``arnoldi_steps``.
    """
    n = op.n
    if not unfiltered and n > 20:
        A = LinearOperator((n, n), matvec=op.matvec, dtype=float)
        v0 = np.random.default_rng(seed).standard_normal(n)
        try:
            ev = eigs(
                A,
                k=settings.arpack_eigenvalues,
                which="LM",
                tol=settings.arpack_tol,
                maxiter=settings.arpack_maxiter,
                ncv=min(n - 1, settings.arpack_ncv),
                v0=v0,
                return_eigenvectors=False,
            )
            return float(np.max(np.abs(ev))), "arpack"
        except (ArpackNoConvergence, ArpackError):
            pass
    # Unfiltered, delta >= 2: N eigenvalues in a thin ring around |lambda| ~ 1 (a non-normal,
    # Toeplitz-like matrix), where ARPACK does not converge in reasonable time.
    return _arnoldi_rho(op, seed=seed, steps=settings.arnoldi_steps), "arnoldi estimate"


