"""Tests of rcopt.ilc_convergence: ERRATA 3's table, the fast operator and Krylov numbers against
the dense reference, the frequency-domain condition, long horizons without dense algebra, the
lifted model against the simulated closed loop, and the analysis' settings."""

from __future__ import annotations

import numpy as np
import pytest

from rcopt import ilc_convergence as ic
from rcopt.dynamics import planar_arm
from rcopt.errors import InputError
from rcopt.ilc import q_filter, q_filter_pole

RNG_SEED = 20261213

# ERRATA 3's table: Kp = kp = 100, Kd = kd = 20, h = 1 ms, T = 1 s.
# Delta (samples): (rho, ||I - S H||_2, ||Q (I - S H)||_2 with Q at 20 Hz)
ERRATA_ILC_TABLE = {
    0: (1.000, 1.010, 0.877),
    1: (0.980, 0.990, 0.859),
    2: (1.010, 1.010, 0.842),
    5: (1.019, 1.020, 0.790),
    10: (1.035, 1.042, 0.708),
    20: (1.063, 1.086, 0.608),
}


@pytest.mark.parametrize("delta", sorted(ERRATA_ILC_TABLE))
def test_errata_ilc_table(delta):
    rho_ref, norm_ref, qnorm_ref = ERRATA_ILC_TABLE[delta]
    kw = dict(sample_time_s=1e-3, duration_s=1.0, Delta_s=delta * 1e-3)
    r = ic.ilc_convergence(100, 20, 100, 20, **kw)
    j = r.joints[0]
    assert j.norm == pytest.approx(norm_ref, abs=1e-3)
    # only Delta = 1 ms converges monotonically without a Q-filter
    assert (j.verdict == "monotonic") == (delta == 1)
    if delta <= 1:
        assert j.rho_method == "triangular (exact)"
        assert j.rho == pytest.approx(rho_ref, abs=1e-3)
        assert j.norm <= j.norm_upper_bound * (1 + 1e-9)
    else:
        assert j.rho == pytest.approx(rho_ref, abs=2e-3)  # an Arnoldi estimate
        assert j.verdict == "not convergent"
    rq = ic.ilc_convergence(100, 20, 100, 20, q_filter_cutoff_hz=20.0, **kw)
    assert rq.joints[0].norm == pytest.approx(qnorm_ref, abs=1e-3)
    assert rq.verdict == "monotonic"


@pytest.mark.parametrize(
    ("delta", "fc", "kp", "kd"),
    [
        (0, None, 100, 20),
        (1, None, 100, 20),
        (3, None, 100, 20),
        (1, 20.0, 100, 20),
        (4, 35.0, 100, 20),
        (3, 150.0, 300, 60),  # Q-filtered with norm 2.26 >= 1: rho decides (asymptotic)
        (7, None, 100, 20),
    ],
)
def test_fast_operator_and_numbers_agree_with_the_dense_reference(delta, fc, kp, kd):
    kw = dict(sample_time_s=1e-3, duration_s=0.3, Delta_s=delta * 1e-3, q_filter_cutoff_hz=fc)
    X = ic.lifted_ilc_matrix(100, 20, kp, kd, **kw)
    op = ic.lifted_ilc_operator(100, 20, kp, kd, **kw)
    rng = np.random.default_rng(RNG_SEED + delta)
    v = rng.standard_normal(X.shape[0])
    np.testing.assert_allclose(op.matvec(v), X @ v, atol=1e-12)
    np.testing.assert_allclose(op.rmatvec(v), X.T @ v, atol=1e-12)
    fast = ic.ilc_convergence(100, 20, kp, kd, **kw).joints[0]
    dense = ic.ilc_convergence(100, 20, kp, kd, method="dense", **kw).joints[0]
    assert fast.norm == pytest.approx(dense.norm, rel=1e-6)
    assert fast.norm <= dense.norm * (1 + 1e-9)  # a Ritz value is a lower bound
    if fast.rho is None:
        # skipped only where it cannot change the verdict: rho <= norm < 1
        assert fast.rho_method == "not computed" and "decides the verdict" in fast.rho_reason
        assert dense.rho <= dense.norm < 1.0
    else:
        tol = 1e-9 if fast.rho_method == "triangular (exact)" else 2.5e-3
        assert fast.rho == pytest.approx(dense.rho, abs=tol)
        assert fast.rho_reason == ""
    assert fast.verdict == dense.verdict


def test_rho_is_computed_only_where_it_decides_the_verdict(monkeypatch):
    """Q-filtered or delta >= 2: the Krylov rho runs only when the norm is not below 1."""
    calls = []
    real = ic._rho_krylov
    monkeypatch.setattr(ic, "_rho_krylov", lambda *a, **k: calls.append(1) or real(*a, **k))
    kw = dict(sample_time_s=1e-3, duration_s=0.5)
    settled = ic.ilc_convergence(100, 20, 100, 20, Delta_s=5e-3, q_filter_cutoff_hz=20.0, **kw)
    j = settled.joints[0]
    assert calls == [] and j.rho is None and j.rho_method == "not computed"
    assert j.verdict == "monotonic" and f"{j.norm_upper_bound:.4f} < 1" in j.rho_reason
    deciding = ic.ilc_convergence(100, 20, 100, 20, Delta_s=5e-3, **kw)
    assert calls == [1] and deciding.joints[0].rho > 1.0  # norm 1.02 >= 1: rho says "not"
    assert deciding.verdict == "not convergent"
    exact = ic.ilc_convergence(100, 20, 100, 20, Delta_s=1e-3, **kw).joints[0]
    assert calls == [1] and exact.rho_method == "triangular (exact)"  # free, always given


def test_fft_length_is_the_smallest_even_5_smooth_length():
    def smooth(m):
        for p in (2, 3, 5):
            while m % p == 0:
                m //= p
        return m == 1

    for n in (2, 3, 7, 11999, 79999, 80001, 2**17 + 1):
        L = ic._fft_length(n)
        assert L >= n and L % 2 == 0 and smooth(L)
        assert not any(smooth(m) for m in range(max(n, 2) + (max(n, 2) % 2), L, 2))


def test_markov_parameters_by_doubling_match_the_sequential_recursion():
    from scipy.linalg import expm

    h, n = 1e-3, 5000
    big = np.zeros((3, 3))
    big[:2, :2] = [[0.0, 1.0], [-100.0, -20.0]]
    big[1, 2] = 1.0
    E = expm(big * h)
    x, ref = E[:2, 2].copy(), np.empty((n, 2))
    for m in range(n):
        ref[m] = x
        x = E[:2, :2] @ x
    ge, gv = ic.ilc_markov_parameters(100.0, 20.0, h, n)
    np.testing.assert_allclose(ge, ref[:, 0], rtol=0, atol=1e-14 * np.max(np.abs(ref[:, 0])))
    np.testing.assert_allclose(gv, ref[:, 1], rtol=0, atol=1e-14 * np.max(np.abs(ref[:, 1])))


def test_q_filter_magnitude_matches_rcopt_ilc_q_filter_in_the_interior():
    h, fc, n = 1e-3, 20.0, 4000
    w_test = np.array([2 * np.pi * 5, 2 * np.pi * 20, 2 * np.pi * 60])
    _, cond_q = ic.ilc_frequency_condition(
        0, 0, 0, 0, sample_time_s=h, Delta_s=0.0, q_filter_cutoff_hz=fc, omega_rad_s=w_test
    )  # with zero learning gains the condition is |Q| itself
    t = np.arange(n) * h
    for w, mag in zip(w_test, cond_q, strict=True):
        y = q_filter(np.cos(w * t), fc, h)
        mid = slice(n // 4, 3 * n // 4)
        assert np.max(np.abs(y[mid])) == pytest.approx(mag, rel=1e-3)


def test_frequency_condition_is_the_long_horizon_norm():
    w, c = ic.ilc_frequency_condition(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=1e-3)
    r = ic.ilc_convergence(100, 20, 100, 20, sample_time_s=1e-3, duration_s=2.0, Delta_s=1e-3)
    assert r.joints[0].frequency_sup == pytest.approx(np.max(c))
    assert np.max(c) - 1e-4 <= r.joints[0].norm <= np.max(c) * (1 + 1e-9)
    # ERRATA 3: for delta >= 2, Re(z^delta G_v) < 0 from about pi / ((delta - 1/2) h): the
    # condition exceeds 1 there
    w5, c5 = ic.ilc_frequency_condition(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=5e-3)
    first = w5[np.argmax(c5 > 1.0)]
    assert 600 < first < 800  # ERRATA: 693 rad/s (predicted 698)


def test_long_horizon_uses_no_dense_eigendecomposition(monkeypatch):
    real_eigvals, real_svd = np.linalg.eigvals, np.linalg.svd

    def guarded(fn):
        def inner(a, *args, **kw):
            if np.asarray(a).shape[-1] > 500:
                raise AssertionError(f"dense decomposition of a {np.asarray(a).shape} matrix")
            return fn(a, *args, **kw)

        return inner

    monkeypatch.setattr(np.linalg, "eigvals", guarded(real_eigvals))
    monkeypatch.setattr(np.linalg, "svd", guarded(real_svd))
    for fc, delta in ((None, 1), (20.0, 5)):
        r = ic.ilc_convergence(
            [100, 120],
            [20, 25],
            [100, 50],
            [20, 10],
            sample_time_s=1e-3,
            duration_s=4.0,
            Delta_s=delta * 1e-3,
            q_filter_cutoff_hz=fc,
        )
        assert r.n_samples == 4000 and len(r.joints) == 2 and r.convergent


def test_ilc_inputs_and_torque_form():
    with pytest.raises(InputError, match="whole number of samples"):
        ic.ilc_convergence(100, 20, 100, 20, sample_time_s=1e-3, duration_s=1.0, Delta_s=1.5e-3)
    r = ic.ilc_convergence(
        100, 20, 100, 20, sample_time_s=1e-3, duration_s=1.0, Delta_s=1e-3, form="torque"
    )
    assert not r.analysed and r.verdict == "not analysed" and not r.convergent
    assert "M^-1" in r.reason


def test_lifted_model_is_the_simulated_closed_loop():
    """The lifted map W -> E that the ILC analysis uses (ZOH Markov parameters of
    e'' + Kd e' + Kp e = -w) is what the compiled closed loop does: the simulator, fed a small
    learning input u_l = M w at rest with an exact model, gives e = -G_e W (two independent
    codes: rcopt.simulation's RK4 rollout and rcopt.ilc_convergence's Markov parameters)."""
    from scipy.linalg import toeplitz

    from rcopt.simulation import ClosedLoopRollout

    arm = planar_arm([5.0, 3.0], [1.0, 1.0], inertias=[2.0, 5.0], gravity=0.0)
    N, h = 200, 1e-3
    r = ClosedLoopRollout(arm, arm, observer_form="A", n_steps=N, sample_time_s=h, backend="vm")
    q0 = np.array([0.3, 0.8])
    stage = np.concatenate([q0, np.zeros(6)])  # q_r, dq_r, ddq_r, tau_d
    stages = np.tile(np.concatenate([stage, stage, stage]), (N, 1))
    params = np.array([100.0, 100.0, 20.0, 20.0, 40.0, 40.0])  # Kp, Kd, observer gain
    x0 = np.concatenate([q0, np.zeros(2), r.observer.initial_state(q0, np.zeros(2), [40, 40])])
    W = 1e-6 * np.random.default_rng(0).standard_normal((N + 1, 2))
    held = np.zeros((4, N + 1))
    held[:2] = (W @ np.asarray(arm.M(q0)).T).T
    _, sig, _ = r.run(x0, held, stages, params)
    e = sig[:2].T
    ge, _ = ic.ilc_markov_parameters(100.0, 20.0, h, N)
    predicted = -(np.tril(toeplitz(ge)) @ W[:N])
    assert np.max(np.abs(e[1:] - predicted)) < 1e-5 * np.max(np.abs(predicted))


def test_settings_defaults_are_used_and_passed_down():
    cfg = ic.IlcAnalysisSettings()
    kw = dict(sample_time_s=1e-3, duration_s=1.0, Delta_s=1e-3)
    default = ic.ilc_convergence(100, 20, 100, 20, **kw)
    assert default.settings == cfg
    # the default frequency grid: log-spaced from 0.1 rad/s and linear, up to pi / h
    w, _ = ic.ilc_frequency_condition(100, 20, 100, 20, sample_time_s=1e-3, Delta_s=1e-3)
    nyquist = np.pi / 1e-3
    expected = np.unique(np.r_[np.geomspace(0.1, nyquist, 2000), np.linspace(0, nyquist, 2001)])
    np.testing.assert_array_equal(w, expected)
    np.testing.assert_array_equal(default.omega_rad_s, expected)
    # smaller budgets reach the Krylov methods and the grid
    small = ic.IlcAnalysisSettings(
        lanczos_max_steps=10, frequency_log_points=5, frequency_linear_points=7
    )
    r = ic.ilc_convergence(100, 20, 100, 20, settings=small, **kw)
    assert r.settings is small
    assert r.joints[0].norm_method == "lanczos (10 steps)"
    assert r.omega_rad_s.size <= 12 and r.condition.shape == (1, r.omega_rad_s.size)
    assert r.joints[0].norm <= default.joints[0].norm * (1 + 1e-12)  # a Ritz value from below
    with pytest.raises(InputError, match="lanczos_max_steps = 0; expected a whole number >= 1"):
        ic.IlcAnalysisSettings(lanczos_max_steps=0)
    with pytest.raises(InputError, match="arpack_tol = -1.0; expected a number > 0"):
        ic.IlcAnalysisSettings(arpack_tol=-1.0)


def test_docstring_examples_run():
    import doctest

    result = doctest.testmod(ic, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 7 and result.failed == 0


@pytest.mark.parametrize(
    ("delta", "fc", "kp", "kd", "n"),
    [
        (1, 20.0, 100, 20, 300),
        (1, 50.0, 150, 30, 400),  # the audit's Q-filtered gains: norm 0.976
        (0, 20.0, 100, 20, 300),
        (2, None, 100, 20, 300),
        (2, 50.0, 100, 20, 500),
        (5, 20.0, 100, 20, 300),
        (3, 35.0, 100, 20, 250),
    ],
)
def test_proven_upper_bound_is_above_the_dense_norm_and_close_to_it(delta, fc, kp, kd, n):
    """Q-filtered / delta >= 2: the banded Cholesky bound is >= the SVD norm and within 2.5 %,
    from the exact norm and from a lower bound 0.1 % below it."""
    h = 1e-3
    X = ic.lifted_ilc_matrix(100, 20, kp, kd, sample_time_s=h, duration_s=n * h,
                             Delta_s=delta * h, q_filter_cutoff_hz=fc)
    true = float(np.linalg.norm(X, 2))
    ge, gv = ic.ilc_markov_parameters(100, 20, h, n)
    a = None if fc is None else q_filter_pole(fc, h)
    for lower in (true * (1 - 1e-9), true * 0.999):
        hi, how = ic._lifted_upper_bound(kp * ge + kd * gv, delta, a, lower,
                                         ic.IlcAnalysisSettings())
        assert true <= hi <= true * 1.025, how
    # the tail term vanishes when every lag is kept: the bound is then within 1e-6
    hi, how = ic._lifted_upper_bound(kp * ge + kd * gv, delta, a, true * (1 - 1e-9),
                                     ic.IlcAnalysisSettings(bound_max_tail=1e-14,
                                                            bound_min_tail=1e-14))
    assert true <= hi <= true * (1 + 1e-6), how


def test_band_of_t_t_transpose_matches_the_dense_product():
    h, n = 1e-3, 120
    ge, gv = ic.ilc_markov_parameters(100, 20, h, n)
    for delta in (0, 1, 2, 6):
        T = ic.lifted_ilc_matrix(100, 20, 100, 20, sample_time_s=h, duration_s=n * h,
                                 Delta_s=delta * h)
        tt, W, err = ic._tt_band(100 * ge + 20 * gv, delta, n)
        G = T @ T.T
        assert np.all(np.abs(np.tril(G, -(W + 1))) == 0.0)
        for lag in range(W + 1):
            np.testing.assert_allclose(tt[W - lag, lag:], np.diagonal(G, lag), atol=1e-13)


def test_q_filtered_verdict_rests_on_the_upper_bound(monkeypatch):
    """The Lanczos value is a lower bound: with an upper bound >= 1 the law is not monotonic."""
    kw = dict(sample_time_s=1e-3, duration_s=0.5, Delta_s=2e-3, q_filter_cutoff_hz=20.0)
    ok = ic.ilc_convergence(100, 20, 100, 20, **kw).joints[0]
    assert ok.verdict == "monotonic" and ok.norm <= ok.norm_upper_bound < 1.0
    assert ok.norm_bound_method.startswith("banded Cholesky")
    assert "proven upper bound" in ok.reason
    monkeypatch.setattr(ic, "_lifted_upper_bound", lambda *a, **k: (1.02, "test"))
    j = ic.ilc_convergence(100, 20, 100, 20, **kw).joints[0]
    assert j.norm == pytest.approx(ok.norm) and j.norm < 1.0
    assert j.verdict != "monotonic" and j.rho is not None
    assert "not certified" in j.reason and "1.0200 (upper bound)" in j.reason


def _old_a_band(hcol, delta, a, L, ss):
    """The band of A = ss K K^T - T T^T as the bound formed it before (whole-array numpy)."""
    tt, W, _ = ic._tt_band(hcol, delta, L)
    W2 = max(W, 2)
    kk, _, _ = ic._kk_band(a, hcol.size, W2)
    return ss * kk - np.asarray(tt), W2


@pytest.mark.parametrize(("delta", "fc"), [(1, 20.0), (5, 20.0), (3, None)])
def test_band_columns_and_blocks_are_the_whole_band_entry_by_entry(delta, fc):
    """_a_columns gives the numbers of ss K K^T - T T^T bit for bit, and a block is the band
    of the principal submatrix (entries reaching above its first row dropped)."""
    h, n = 1e-3, 3000
    ge, gv = ic.ilc_markov_parameters(100, 20, h, n)
    hcol = 100 * ge + 20 * gv
    a = None if fc is None else q_filter_pole(fc, h)
    L, ss = 400, 0.85**2
    A_old, W = _old_a_band(hcol, delta, a, L, ss)
    parts = ic._tt_parts(hcol, delta, L)
    kk3, _, _ = ic._kk_diagonals(a, n)
    np.testing.assert_array_equal(ic._a_columns(parts, kk3, ss, 0, n), A_old)
    lo, hi = 1234, 2345
    blk = ic._a_columns(parts, kk3, ss, lo, hi)
    dense = np.zeros((hi - lo, hi - lo))
    for ell in range(W + 1):
        dense[np.arange(hi - lo - ell), np.arange(ell, hi - lo)] = blk[W - ell, ell:]
    ref = np.zeros_like(dense)
    for ell in range(W + 1):  # the principal submatrix from the whole band
        ref[np.arange(hi - lo - ell), np.arange(ell, hi - lo)] = A_old[W - ell, lo + ell : hi]
    np.testing.assert_array_equal(dense, ref)


def test_abs_sums_are_the_one_and_infinity_norms_of_the_factor():
    rng = np.random.default_rng(RNG_SEED)
    W, n = 7, 50
    R = np.asfortranarray(rng.standard_normal((W + 1, n)))
    for ell in range(1, W + 1):
        R[W - ell, :ell] = 0.0
    dense = np.zeros((n, n))
    for ell in range(W + 1):
        dense[np.arange(n - ell), np.arange(ell, n)] = R[W - ell, ell:]
    col, row = ic._abs_sums(R.copy(order="F"))
    assert col == np.abs(dense).sum(axis=0).max()
    assert row == pytest.approx(np.abs(dense).sum(axis=1).max(), rel=1e-14)
    v = ic._row_sums_of_gram(R.copy(order="F"))
    np.testing.assert_allclose(v, (np.abs(dense).T @ np.abs(dense)).sum(axis=1), rtol=1e-13)


def test_early_rejection_on_principal_blocks_gives_the_whole_band_bound(monkeypatch):
    """The try at the Lanczos value fails; the leading/trailing blocks reject it without the
    whole band's factorisation, and the bound is bit for bit the one without the blocks."""
    h, n = 1e-3, 8000
    ge, gv = ic.ilc_markov_parameters(100, 20, h, n)
    hcol = 100 * ge + 20 * gv
    a = q_filter_pole(20.0, h)
    lower = 0.8593554871
    calls = []
    factor = ic._factor

    def counted(B):
        calls.append(B.shape[1])
        return factor(B)

    monkeypatch.setattr(ic, "_factor", counted)
    hi, how = ic._lifted_upper_bound(hcol, 1, a, lower, ic.IlcAnalysisSettings())
    assert calls.count(n) == 1 and calls[:2] == [2000, 2000], calls  # sigma_1: blocks only
    calls.clear()
    monkeypatch.setattr(ic, "_BLOCK_COLUMNS", 10**9)  # no blocks: the whole band every time
    hi_full, how_full = ic._lifted_upper_bound(hcol, 1, a, lower, ic.IlcAnalysisSettings())
    assert calls == [n, n]  # sigma_1 fails on the whole band, sigma_2 succeeds
    assert (hi, how) == (hi_full, how_full)


@pytest.mark.parametrize("delta", [1, 5])
def test_repeated_interior_block_bound_is_close_to_the_whole_band_one(monkeypatch, delta):
    """At N = 16 000 (20 Hz Q-filter) the bound comes from three small factorisations (head,
    one repeated interior block, tail); it is above the Lanczos value and the whole band's
    proven bound, and within 1e-6 of the latter (the Cholesky rounding term counted twice on
    the overlaps); below the norm the three-block test proves nothing."""
    h, n = 1e-3, 16000
    ge, gv = ic.ilc_markov_parameters(100, 20, h, n)
    hcol = 100 * ge + 20 * gv
    a = q_filter_pole(20.0, h)
    lower, _, _ = ic._lanczos_norm(ic._Lifted(hcol, delta, a), seed=0, tol=1e-7, max_steps=300)
    cfg = ic.IlcAnalysisSettings()
    hi, how = ic._lifted_upper_bound(hcol, delta, a, lower, cfg)
    assert "repeated interior block" in how, how
    monkeypatch.setattr(ic, "_repeated_block_test", lambda *a, **k: None)
    hi_full, how_full = ic._lifted_upper_bound(hcol, delta, a, lower, cfg)
    assert "repeated" not in how_full
    assert lower <= hi_full <= hi <= hi_full * (1 + 1e-6), (how, how_full)
    monkeypatch.undo()
    parts = ic._tt_parts(hcol, delta, 632)
    kk3, _, _ = ic._kk_diagonals(a, n)
    assert ic._repeated_block_test(parts, kk3, (0.97 * lower) ** 2, 2000) is None


def test_single_threaded_blas_sets_one_thread_and_restores_the_count():
    libs = ic._SingleThreadedBlas._find()
    if not libs:
        pytest.skip("no OpenBLAS among the loaded libraries")
    before = [int(get()) for get, _ in libs]
    with ic._SingleThreadedBlas():
        assert [int(get()) for get, _ in libs] == [1] * len(libs)
        with ic._SingleThreadedBlas():  # nested: still one, and one again after
            pass
        assert [int(get()) for get, _ in libs] == [1] * len(libs)
    assert [int(get()) for get, _ in libs] == before
