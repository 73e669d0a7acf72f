"""Tests of rcopt.ilc: the anticipatory PD-type learning law (ERRATA 3) and the Q-filter.

Oracles: the law written out sample by sample, the hand-written update of
benchmarks/ilc_numpy_rk4.py (u_l + M_n(q_r) (kp e + kd edot) shifted by 10 samples), the
Q-filter's definition in ERRATA 3 (dense F^T F, rows scaled to unit DC gain), and ERRATA 3's
convergence condition for delta = 1 on a lifted linear model.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import cont2discrete

from rcopt.errors import InputError
from rcopt.ilc import (
    AnticipatoryILC,
    anticipatory_update,
    delta_samples,
    q_filter,
    q_filter_matrix,
    q_filter_pole,
    shift_ahead,
)

ROOT = Path(__file__).resolve().parents[1]


def test_delta_samples_rounds():
    assert delta_samples(0.010, 0.001) == 10
    assert delta_samples(0.0014, 0.001) == 1
    assert delta_samples(0.0, 0.001) == 0
    with pytest.raises(InputError, match="Delta_s"):
        delta_samples(-0.01, 0.001)


def test_shift_ahead_holds_the_last_sample():
    x = np.arange(6.0)[:, None] * [1.0, -1.0]
    assert shift_ahead(x, 2)[:, 0].tolist() == [2, 3, 4, 5, 5, 5]
    assert shift_ahead(x, 0).tolist() == x.tolist()
    assert shift_ahead(x, 99)[:, 1].tolist() == [-5.0] * 6
    y = shift_ahead(x, 0)
    y[0, 0] = 42.0
    assert x[0, 0] == 0.0  # a copy, never a view


def test_update_matches_the_law_sample_by_sample():
    rng = np.random.default_rng(0)
    N, n, d = 30, 2, 3
    prev, e, de = (rng.normal(size=(N, n)) for _ in range(3))
    kp, kd = np.array([5.0, 2.0]), np.array([0.5, 0.1])
    got = anticipatory_update(prev, e, de, kp=kp, kd=kd, delta=d)
    for k in range(N):
        j = min(k + d, N - 1)
        assert np.allclose(got[k], prev[k] + kp * e[j] + kd * de[j], rtol=1e-15)


def test_scaled_law_matches_the_hand_written_benchmark_update():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import ilc_numpy_rk4 as nb
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    q_r, _ = nb.reference_samples()
    M_ref = np.stack([nb.mass_matrix(q, nb.M1_NOM, nb.M2_NOM) for q in q_r])
    law = AnticipatoryILC(
        form="scaled", kp=[5.0, 5.0], kd=[0.5, 0.5], delta=10, sample_time_s=1e-3, M_ref=M_ref
    )
    rng = np.random.default_rng(1)
    v = law.initial_state(q_r.shape[0])
    u_ref = np.zeros_like(v)
    for _ in range(3):
        e, de = rng.normal(size=v.shape), rng.normal(size=v.shape)
        v = law.update(v, e, de)
        u_ref = nb.learning_update(u_ref, e, de, q_r)
        assert np.allclose(law.learning_input(v), u_ref, rtol=1e-12, atol=1e-12)
    assert "10 samples" in law.describe_gains() and "no Q-filter" in law.describe_gains()


def test_torque_form_is_the_state():
    law = AnticipatoryILC(form="torque", kp=[2.0], kd=[0.0], delta=1, sample_time_s=1e-3)
    v = law.update(law.initial_state(4), np.ones((4, 1)), np.zeros((4, 1)))
    assert law.learning_input(v)[:, 0].tolist() == [2.0] * 4
    assert "N m/rad" in law.describe_gains()


def test_q_filter_is_the_errata_filter_and_applied_after_the_update():
    N, fc, h = 60, 20.0, 1e-3
    a = q_filter_pole(fc, h)
    assert np.isclose(a, np.exp(-2 * np.pi * fc * h))
    F = np.zeros((N, N))
    for k in range(N):
        F[k, : k + 1] = (1 - a) * a ** (k - np.arange(k + 1))
    FtF = F.T @ F
    Q = FtF / FtF.sum(axis=1, keepdims=True)
    assert np.allclose(q_filter_matrix(N, fc, h), Q, atol=1e-14)
    rng = np.random.default_rng(2)
    prev, e, de = (rng.normal(size=(N, 2)) for _ in range(3))
    got = anticipatory_update(prev, e, de, kp=1.0, kd=0.5, delta=1, cutoff_hz=fc, sample_time_s=h)
    raw = anticipatory_update(prev, e, de, kp=1.0, kd=0.5, delta=1)
    assert np.allclose(got, Q @ raw, atol=1e-13)
    assert np.allclose(q_filter(np.full((N, 2), 3.0), fc, h), 3.0)
    with pytest.raises(InputError, match="sample_time_s"):
        anticipatory_update(prev, e, de, kp=1.0, kd=0.5, delta=1, cutoff_hz=fc)


def test_errata_convergence_condition_for_one_sample_shift():
    """ERRATA 3: for delta = 1 the lifted iteration W <- (I - S H) W has rho = |1 - h1| with
    h1 = kp g_e1 + kd g_v1 ~ kd h + kp h^2/2; it converges for 0 < h1 < 2 and diverges beyond.
    Checked on the exact per-joint error model e'' + Kd e' + Kp e = -w (ZOH, h = 1 ms)."""
    h, N = 1e-3, 200
    A = np.array([[0.0, 1.0], [-100.0, -20.0]])
    B = np.array([[0.0], [-1.0]])
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), h, method="zoh")
    markov = [np.linalg.matrix_power(Ad, k) @ Bd for k in range(N)]
    Ge = np.zeros((N, N))  # e(t_{k+1}) from w(t_0..t_k)
    Gv = np.zeros((N, N))
    for i in range(N):
        for j in range(i + 1):
            Ge[i, j], Gv[i, j] = markov[i - j][0, 0], markov[i - j][1, 0]

    def spectral_radius(kp, kd):
        # learning: w_{i+1}(t_k) = w_i(t_k) + kp e_i(t_{k+1}) + kd de_i(t_{k+1})
        T = np.eye(N) + kp * Ge + kd * Gv
        return np.max(np.abs(np.linalg.eigvals(T)))

    for kp, kd in ((100.0, 20.0), (0.0, 1500.0)):
        h1 = -(kp * Ge[0, 0] + kd * Gv[0, 0])
        assert 0 < h1 < 2
        assert np.isclose(spectral_radius(kp, kd), abs(1 - h1), rtol=1e-6)
        assert spectral_radius(kp, kd) < 1
    assert spectral_radius(0.0, 5000.0) > 1  # h1 ~ 5: diverges (the guard test's gain)


def test_invalid_settings_are_rejected():
    with pytest.raises(InputError, match="M_ref"):
        AnticipatoryILC(form="scaled", kp=[1.0], kd=[1.0], delta=1, sample_time_s=1e-3)
    with pytest.raises(InputError, match="M_ref has shape"):
        AnticipatoryILC(
            form="scaled", kp=[1.0, 1.0], kd=[1.0, 1.0], delta=1, sample_time_s=1e-3,
            M_ref=np.zeros((5, 3, 3)),
        )
    with pytest.raises(InputError, match="expected one of"):
        AnticipatoryILC(form="lifted", kp=[1.0], kd=[1.0], delta=1, sample_time_s=1e-3)
    with pytest.raises(InputError, match="kp"):
        AnticipatoryILC(form="torque", kp=[-1.0], kd=[1.0], delta=1, sample_time_s=1e-3)
    with pytest.raises(InputError, match="shape"):
        anticipatory_update(np.zeros((4, 2)), np.zeros((3, 2)), np.zeros((4, 2)),
                            kp=1.0, kd=1.0, delta=1)


def test_docstring_examples_run():
    import doctest

    import rcopt.ilc as module

    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 2 and result.failed == 0
