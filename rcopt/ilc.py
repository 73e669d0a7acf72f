"""Learning laws of the repetitive controller (ERRATA 3) and their filters.

This module starts with the zero-phase Q-filter that the learning law and the convergence
analysis (:mod:`rcopt.stability`) share, so that the filter simulated is the filter proven.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from rcopt._validation import check_scalar

__all__ = ["q_filter", "q_filter_matrix", "q_filter_pole"]


def q_filter_pole(cutoff_hz: float, sample_time_s: float) -> float:
    """Pole ``a = exp(-2 pi f_c h)`` of the first-order low-pass behind the Q-filter."""
    fc = check_scalar("cutoff_hz", cutoff_hz, positive=True)
    h = check_scalar("sample_time_s", sample_time_s, positive=True)
    return float(np.exp(-2.0 * np.pi * fc * h))


def q_filter(u: np.ndarray, cutoff_hz: float, sample_time_s: float) -> np.ndarray:
    """Zero-phase low-pass Q-filter of ERRATA 3, applied along axis 0.

    .. math::

        Q = \\operatorname{diag}(F^T F \\mathbf 1)^{-1} F^T F, \\qquad
        (F u)_k = (1 - a) \\sum_{j \\le k} a^{k-j} u_j, \\quad a = e^{-2\\pi f_c h},

    i.e. a causal first-order low-pass, then the same filter run backwards, each row scaled to
    unit DC gain so that a constant passes unchanged. Cost O(N), no N x N matrix.

    Parameters
    ----------
    u : array_like, shape (N,) or (N, n_joints)
        Signal sampled at ``sample_time_s``.
    cutoff_hz : float
        Cutoff frequency f_c, Hz.
    sample_time_s : float
        Sample time h, s.

    Returns
    -------
    numpy.ndarray
        ``Q u``, same shape as ``u``.

    Examples
    --------
    >>> import numpy as np
    >>> np.allclose(q_filter(np.ones(50), 20.0, 1e-3), 1.0)
    True
    """
    a = q_filter_pole(cutoff_hz, sample_time_s)
    x = np.asarray(u, dtype=float)
    b, den = [1.0 - a], [1.0, -a]

    def ftf(v: np.ndarray) -> np.ndarray:
        y = lfilter(b, den, v, axis=0)  # F v
        return lfilter(b, den, y[::-1], axis=0)[::-1]  # F^T (F v)

    scale = ftf(np.ones(x.shape[0]))
    if x.ndim > 1:
        scale = scale.reshape((-1,) + (1,) * (x.ndim - 1))
    return ftf(x) / scale


def q_filter_matrix(n_samples: int, cutoff_hz: float, sample_time_s: float) -> np.ndarray:
    """Dense lifted Q-filter matrix (N x N), for tests and small horizons only."""
    return q_filter(np.eye(int(n_samples)), cutoff_hz, sample_time_s)
