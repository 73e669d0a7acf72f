"""Convergence analysis of the learning laws (rcopt.learning.analysis) against closed forms.

Oracle: the one-step delay x_{k+1} = b u_k, e_k = r_k - c x_k, whose lifted Jacobian is
G = -c b S (S the shift), so that every norm below is known in closed form; a plant
b_p = kappa b is the multiplicative mismatch U = kappa I. Then a random linear system, where
the verdict of the analysis is checked against the iteration itself.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from test_learning import LinearRollout

from rcopt.errors import InputError
from rcopt.learning import (
    GradientILC,
    JacobianOperator,
    LawConvergence,
    NormOptimalILC,
    NormOptimalSolver,
    RelaxationSchedule,
    TrialData,
    TrialMap,
    TrialPoint,
    gradient_convergence,
    norm_optimal_convergence,
    pd_convergence,
    power_method_upper_factor,
)

N = 10
B_GAIN, C_GAIN = 0.5, 1.5  # g = -c b = -0.75


def _delay(kappa: float = 1.0):
    ro = LinearRollout(np.zeros((1, 1)), [[kappa * B_GAIN]], [[C_GAIN]], N)
    return ro, TrialMap(ro, backend="vm")


def _point(rng):
    return TrialPoint(x0=np.zeros(1), d=np.zeros((N + 1, 1)),
                      stages=np.hstack([rng.standard_normal((N, 1)), np.zeros((N, 2))]),
                      params=np.zeros(1))


def test_shift_system_lifted_matrix_is_g_times_the_shift():
    ro, _ = _delay()
    np.testing.assert_array_equal(ro.lifted(), -B_GAIN * C_GAIN * np.eye(N + 1, k=-1))


@pytest.mark.parametrize("beta_g2", [0.5, 1.9, 2.1])
def test_gradient_model_bound_in_closed_form(beta_g2):
    ro, tm = _delay()
    g2 = (B_GAIN * C_GAIN) ** 2
    beta = beta_g2 / g2
    pt = _point(np.random.default_rng(0))
    dense = JacobianOperator.from_trial_map(tm, pt, np.zeros((N + 1, 1)), dense=True)
    r = gradient_convergence(beta, dense)
    assert isinstance(r, LawConvergence)
    assert r.status == "proven" and r.value == pytest.approx(beta_g2, rel=1e-12)
    assert r.holds == (beta_g2 <= 2.0) and r.margin == pytest.approx(2.0 - beta_g2)
    # products only: an upper bound with a stated failure probability, above the true value
    est = gradient_convergence(beta, JacobianOperator.from_trial_map(tm, pt, np.zeros((N + 1, 1))))
    assert est.status == "estimated"
    assert est.value >= beta_g2 * (1 - 1e-12)
    assert est.value <= beta_g2 * power_method_upper_factor(N + 1, 29, 1e-3) * (1 + 1e-9)
    assert "probability" in est.reason


@pytest.mark.parametrize("kappa", [0.3, 1.0, 2.5, -0.2])
def test_gradient_plant_condition_in_closed_form(kappa):
    """||I - beta G_p G^T|| = max(1, |1 - beta kappa g^2|)."""
    ro, tm = _delay()
    rop, tmp = _delay(kappa)
    g2 = (B_GAIN * C_GAIN) ** 2
    beta = 1.0 / g2
    model = JacobianOperator.from_matrix(ro.lifted(), (N + 1, 1))
    plant = JacobianOperator.from_matrix(rop.lifted(), (N + 1, 1))
    r = gradient_convergence(beta, model, plant=plant)
    expected = max(1.0, abs(1.0 - beta * kappa * g2))
    assert r.value == pytest.approx(expected, rel=1e-12)
    assert r.holds == (0.0 <= kappa <= 2.0) and r.status == "proven"
    assert r.scope == "plant's linearisation"


@pytest.mark.parametrize("kappa", [0.5, 1.0, 1.9, 2.2, -0.1])
def test_norm_optimal_plant_condition_in_closed_form(kappa):
    """L_p = I - kappa q g^2 S (q g^2 S^T S + r)^-1 S^T: eigenvalues 1 and
    1 - kappa q g^2 / (q g^2 + r); monotone iff 0 <= kappa <= 2 (q g^2 + r) / (q g^2)."""
    ro, _ = _delay()
    rop, _ = _delay(kappa)
    q, r = 2.0, 0.5
    qg2 = q * (B_GAIN * C_GAIN) ** 2
    model = JacobianOperator.from_matrix(ro.lifted(), (N + 1, 1))
    plant = JacobianOperator.from_matrix(rop.lifted(), (N + 1, 1))
    res = norm_optimal_convergence([q], [r], model, plant=plant)
    expected = max(1.0, abs(1.0 - kappa * qg2 / (qg2 + r)))
    assert res.value == pytest.approx(expected, rel=1e-12)
    assert res.holds == (0.0 <= kappa <= 2.0 * (qg2 + r) / qg2)
    nominal = norm_optimal_convergence([q], [r], model)
    assert nominal.holds and nominal.value == pytest.approx(1.0, rel=1e-12)
    assert nominal.status == "proven"
    operator_only = norm_optimal_convergence([q], [r], JacobianOperator(
        apply=model.apply, apply_transpose=model.apply_transpose, shape=model.shape))
    assert operator_only.holds and "Amann-Owens" in operator_only.reason
    assert norm_optimal_convergence([q], [r], model, s=[0.1]).status == "not analysed"
    assert norm_optimal_convergence(
        [q], [r], JacobianOperator(apply=model.apply, apply_transpose=model.apply_transpose,
                                   shape=model.shape), plant=plant).status == "not analysed"


@pytest.mark.parametrize("g", [0.1, 0.5, 1.0])
def test_relaxed_norm_optimal_condition_in_closed_form(g):
    """With step fraction g: L_p = I - g kappa q g0^2 S (q g0^2 S^T S + r)^-1 S^T, eigenvalues 1
    and 1 - g kappa q g0^2 / (q g0^2 + r); on the model (kappa = 1) <= 1 for every 0 < g <= 1."""
    ro, _ = _delay()
    q, r = 2.0, 0.5
    qg2 = q * (B_GAIN * C_GAIN) ** 2
    model = JacobianOperator.from_matrix(ro.lifted(), (N + 1, 1))
    for kappa in (1.0, 3.0, 6.0):
        plant = JacobianOperator.from_matrix(_delay(kappa)[0].lifted(), (N + 1, 1))
        res = norm_optimal_convergence([q], [r], model, plant=plant, relaxation=g)
        expected = max(1.0, abs(1.0 - g * kappa * qg2 / (qg2 + r)))
        assert res.value == pytest.approx(expected, rel=1e-12)
        assert res.holds == (g * kappa * qg2 / (qg2 + r) <= 2.0)
    nominal = norm_optimal_convergence([q], [r], model, relaxation=g)
    assert nominal.holds and nominal.value == pytest.approx(1.0, rel=1e-12)
    for bad in (0.0, 1.01):
        with pytest.raises(InputError, match="relaxation"):
            norm_optimal_convergence([q], [r], model, relaxation=bad)


@pytest.mark.parametrize("schedule", [
    RelaxationSchedule(initial=1.0, final=0.05, trials=3),
    RelaxationSchedule(initial=1.0, final=0.1, trials=4, kind="geometric"),
    RelaxationSchedule(initial=0.2, final=0.9, trials=2),
])
def test_scheduled_norm_optimal_condition_covers_every_fraction(schedule):
    """The schedule's plant condition is the largest ||L_p(g)|| over the fractions it uses
    (closed form per g: max(1, |1 - g kappa q g0^2 / (q g0^2 + r)|)), found from the two
    extreme fractions; no fraction between them has a larger norm (convexity in g)."""
    ro, _ = _delay()
    q, r = 2.0, 0.5
    qg2 = q * (B_GAIN * C_GAIN) ** 2
    lam = qg2 / (qg2 + r)
    model = JacobianOperator.from_matrix(ro.lifted(), (N + 1, 1))
    gs = schedule.fractions
    assert len(gs) >= 2
    for kappa in (1.0, 2.5, 3.5, 6.0):
        plant = JacobianOperator.from_matrix(_delay(kappa)[0].lifted(), (N + 1, 1))
        res = norm_optimal_convergence([q], [r], model, plant=plant, relaxation=schedule)
        per_g = [norm_optimal_convergence([q], [r], model, plant=plant, relaxation=g).value
                 for g in gs]
        assert per_g == pytest.approx([max(1.0, abs(1.0 - g * kappa * lam)) for g in gs],
                                      rel=1e-12)
        assert res.value == pytest.approx(max(per_g), rel=1e-12)
        assert res.holds == all(g * kappa * lam <= 2.0 for g in gs)
        assert res.status == "proven" and "convexity" in res.reason
        # the same from the list of fractions
        assert norm_optimal_convergence([q], [r], model, plant=plant,
                                        relaxation=list(gs)).value == res.value
        for g in np.linspace(min(gs), max(gs), 7):
            assert max(1.0, abs(1.0 - g * kappa * lam)) <= res.value * (1 + 1e-12)
    # kappa = 3.5: the full step fails on this plant, 0.05 holds: the schedule fails
    plant = JacobianOperator.from_matrix(_delay(3.5)[0].lifted(), (N + 1, 1))
    if max(gs) == 1.0:
        assert not norm_optimal_convergence([q], [r], model, plant=plant,
                                            relaxation=schedule).holds
        assert norm_optimal_convergence([q], [r], model, plant=plant,
                                        relaxation=min(gs)).holds
    nominal = norm_optimal_convergence([q], [r], model, relaxation=schedule)
    assert nominal.holds and nominal.value == pytest.approx(1.0, rel=1e-12)
    for bad in ([], [0.5, 1.2], [0.0]):
        with pytest.raises(InputError, match="relaxation"):
            norm_optimal_convergence([q], [r], model, relaxation=bad)


def test_line_search_rules_are_proven_on_the_model_and_not_analysed_on_the_plant():
    ro, _ = _delay()
    model = JacobianOperator.from_matrix(ro.lifted(), (N + 1, 1))
    r = gradient_convergence(1.0, model, step_rule="conjugate", step_fraction=1.5)
    assert r.holds and r.status == "proven" and r.value == 1.5
    p = gradient_convergence(1.0, model, plant=model, step_rule="line-search")
    assert p.status == "not analysed" and not p.holds
    assert p.as_dict()["value"] is None and np.isnan(p.value)
    with pytest.raises(InputError, match="step_rule"):
        gradient_convergence(1.0, model, step_rule="newton")
    with pytest.raises(InputError, match="shape"):
        JacobianOperator.from_matrix(np.eye(3), (N + 1, 1))


@pytest.fixture(scope="module")
def random_pair():
    rng = np.random.default_rng(31)
    A = np.array([[0.9, 0.2], [-0.1, 0.7]])
    B = rng.standard_normal((2, 2))
    C = rng.standard_normal((2, 2))
    n_steps = 8
    model = LinearRollout(A, B, C, n_steps)
    return rng, A, B, C, n_steps, model


@pytest.mark.parametrize("law", ["gradient", "norm-optimal"])
@pytest.mark.parametrize("mismatch", ["mild", "adverse"])
def test_verdict_is_what_the_iteration_shows(random_pair, law, mismatch):
    """Where the analysis proves monotone convergence, the law run on the plant never
    increases the error from any start; where it fails, the plant's error grows from the
    worst start (the top singular vector of the error map)."""
    rng, A, B, C, n_steps, model = random_pair
    U = np.array([[1.1, 0.1], [-0.05, 0.9]]) if mismatch == "mild" else np.array(
        [[0.2, 1.5], [-1.2, 0.3]])
    plant = LinearRollout(A, B @ U, C, n_steps)
    tm, tmp = TrialMap(model, backend="vm"), TrialMap(plant, backend="vm")
    shape = (n_steps + 1, 2)
    G, Gp = model.lifted(), plant.lifted()
    pt = TrialPoint(x0=np.zeros(2), d=np.zeros(shape),
                    stages=np.hstack([rng.standard_normal((n_steps, 2)),
                                      np.zeros((n_steps, 4))]), params=np.zeros(1))
    mo, po = JacobianOperator.from_matrix(G, shape), JacobianOperator.from_matrix(Gp, shape)
    if law == "gradient":
        beta = 1.0 / np.linalg.norm(G, 2) ** 2
        res = gradient_convergence(beta, mo, plant=po)
        L = np.eye(G.shape[0]) - beta * Gp @ G.T
        ilc = GradientILC(trial_map=tm, x0=pt.x0, stages=pt.stages, params=pt.params)
        state = type(ilc.initial_state(shape[0]))(u_l=np.zeros(shape), step_size=beta)
    else:
        res = norm_optimal_convergence([1.0, 1.0], [0.05, 0.05], mo, plant=po)
        H = G.T @ G + 0.05 * np.eye(G.shape[0])
        L = np.eye(G.shape[0]) - Gp @ np.linalg.solve(H, G.T)
        ilc = NormOptimalILC(solver=NormOptimalSolver(tm, backend="vm"), x0=pt.x0,
                             stages=pt.stages, params=pt.params, q_e=[1.0, 1.0], r=[0.05, 0.05])
        state = ilc.initial_state(shape[0])
    assert res.value == pytest.approx(np.linalg.norm(L, 2), rel=1e-10)
    assert res.holds == (mismatch == "mild"), res.summary()
    # the law on the plant from the worst start: e_0 = top right-singular vector of L
    # (the plant's free error, set through the stage table's reference)
    e0 = np.linalg.svd(L)[2][0].reshape(shape)
    u = ilc.learning_input(state)
    e = e0
    growth = []
    for _ in range(3):
        state = ilc.update(state, TrialData(e=e, de=0 * e, u_l=u, tau_hat=np.zeros(shape)))
        u_new = ilc.learning_input(state)
        e_new = e + (Gp @ (u_new - u).reshape(-1)).reshape(shape)  # the plant's trial
        growth.append(np.linalg.norm(e_new) / np.linalg.norm(e))
        u, e = u_new, e_new
    if res.holds:
        assert max(growth) <= 1.0 + 1e-12, growth
    else:
        assert growth[0] > 1.0 + 1e-6, growth
    assert tmp.n_steps == n_steps


def test_pd_analysis_is_the_existing_one():
    from rcopt.plant_ilc import plant_ilc_analysis
    from rcopt.problem import load_problem, problems_dir

    spec = load_problem(problems_dir() / "painting.toml")
    r = pd_convergence(spec)
    p = plant_ilc_analysis(spec)
    assert r.details.bound.upper == p.bound.upper == r.value
    assert r.holds == p.certified and r.status == "proven"
    assert r.scope == "plant of the file" and "pd law" in r.summary()
    with pytest.raises(InputError, match="scope"):
        pd_convergence(spec, scope="everything")


@pytest.mark.parametrize("rule, preconditioned, around, scope", [
    ("line-search", False, "each trial", "model's linearisation around each trial"),
    ("conjugate", True, "each trial", "model's linearisation around each trial"),
    ("line-search", True, "first trial", "model's linearisation around the first trial"),
])
def test_gradient_line_search_options_are_proven_on_their_own_linearisation(
        rule, preconditioned, around, scope):
    """Each option's claim names the linearisation the step is exact on, and no more; phi
    outside (0, 2) fails; the plant is not analysed for a line search."""
    model = JacobianOperator.from_matrix(np.diag([2.0, 1.0]), (2, 1))
    r = gradient_convergence(1.0, model, step_rule=rule, step_fraction=1.5,
                             preconditioned=preconditioned, adjoint_around=around)
    assert r.status == "proven" and r.holds and r.scope == scope
    assert r.value == 1.5 and r.margin == pytest.approx(0.5)
    assert ("H^-1 G^T e" in r.reason) == preconditioned
    assert ("later trials' linearisations are not analysed" in r.reason) == (
        around == "first trial")
    assert not gradient_convergence(1.0, model, step_rule=rule, step_fraction=2.5,
                                    preconditioned=preconditioned, adjoint_around=around).holds
    assert gradient_convergence(1.0, model, plant=model, step_rule=rule,
                                preconditioned=preconditioned,
                                adjoint_around=around).status == "not analysed"


def test_gradient_fixed_step_has_no_preconditioned_form():
    model = JacobianOperator.from_matrix(np.diag([2.0, 1.0]), (2, 1))
    with pytest.raises(InputError, match="expected a line-search rule"):
        gradient_convergence(0.1, model, preconditioned=True)
    with pytest.raises(InputError, match="expected a line-search rule"):
        gradient_convergence(0.1, model, adjoint_around="first trial")
    with pytest.raises(InputError, match="adjoint_around"):
        gradient_convergence(0.1, model, step_rule="line-search", adjoint_around="last trial")


@pytest.mark.parametrize("law", ["gradient", "norm-optimal"])
@pytest.mark.parametrize("mismatch", ["mild", "adverse"])
def test_matrix_free_plant_condition_equals_the_dense_norm_and_is_only_estimated(
        random_pair, law, mismatch):
    """The plant condition as it runs at the trial's size (products of the two trial maps and
    the Riccati sweep's H^-1, no matrix) on a linear system whose lifted matrices are known:
    the power-method value is the dense SVD's norm (to 1e-6), never above it, and its status
    is "estimated", never "proven", even where the condition holds."""
    from rcopt.learning.analysis import norm_optimal_plant_convergence

    rng, A, B, C, n_steps, model = random_pair
    U = np.array([[1.1, 0.1], [-0.05, 0.9]]) if mismatch == "mild" else np.array(
        [[0.2, 1.5], [-1.2, 0.3]])
    plant = LinearRollout(A, B @ U, C, n_steps)
    tm, tmp = TrialMap(model, backend="vm"), TrialMap(plant, backend="vm")
    shape = (n_steps + 1, 2)
    G, Gp = model.lifted(), plant.lifted()
    pt = TrialPoint(x0=np.zeros(2), d=np.zeros(shape),
                    stages=np.hstack([rng.standard_normal((n_steps, 2)),
                                      np.zeros((n_steps, 4))]), params=np.zeros(1))
    u0 = np.zeros(shape)
    mo = JacobianOperator.from_trial_map(tm, pt, u0)
    po = JacobianOperator.from_trial_map(tmp, pt, u0)
    assert mo.dense is None and po.dense is None
    q, r = np.array([1.0, 2.0]), np.array([0.05, 0.02])
    qd, rd = np.tile(q, shape[0]), np.tile(r, shape[0])
    sq = np.sqrt(qd)
    if law == "gradient":
        beta = 1.0 / np.linalg.norm(G, 2) ** 2
        res = gradient_convergence(beta, mo, plant=po, iterations=50)
        L = np.eye(G.shape[0]) - beta * Gp @ G.T
        dense = gradient_convergence(beta, JacobianOperator.from_matrix(G, shape),
                                     plant=JacobianOperator.from_matrix(Gp, shape))
    else:
        solver = NormOptimalSolver(tm, backend="vm")
        gains = solver.gains(pt, u0, q, r, 0.0)
        res = norm_optimal_plant_convergence(
            q, r, mo, po, lambda v: solver.apply_inverse_hessian(gains, v), relaxation=[0.4, 1.0],
            iterations=50)
        H = G.T @ (qd[:, None] * G) + np.diag(rd)
        step = Gp @ np.linalg.solve(H, G.T * qd[None, :])
        L = max((sq[:, None] * (np.eye(G.shape[0]) - g * step) / sq[None, :] for g in (0.4, 1.0)),
                key=lambda m: np.linalg.norm(m, 2))
        dense = norm_optimal_plant_convergence(q, r, JacobianOperator.from_matrix(G, shape),
                                               JacobianOperator.from_matrix(Gp, shape),
                                               relaxation=[0.4, 1.0])
    exact = np.linalg.norm(L, 2)
    assert dense.status == "proven" and dense.value == pytest.approx(exact, rel=1e-10)
    assert res.status == "estimated", res.summary()
    assert res.value <= exact * (1 + 1e-12)
    assert res.value == pytest.approx(exact, rel=1e-6)
    assert res.holds == dense.holds == (mismatch == "mild"), (res.summary(), dense.summary())
    assert "lower bound" in res.reason


# -- the plant condition of the model-based laws: the relative learning symbol ----------------
# (rcopt.learning.plant_symbol; the loop is painting's: Kp 100, Kd 20, observer A 40 1/s, 1 ms)

LOOP = {"Kp": 100.0, "Kd": 20.0, "observer_gain": 40.0, "sample_time_s": 1e-3}


def _mode_response(rho, w):
    """P_rho(z) from the PD analysis' resolvent (rcopt.plant_ilc.mode_symbol, output e): an
    independent evaluation of the loop the polynomials of plant_symbol describe."""
    from rcopt.plant_ilc import mode_loop, mode_symbol

    m = mode_loop(rho, kp=1.0, kd=0.0, **LOOP)
    return 1.0 - mode_symbol(m, w, delta=0)


def test_mismatch_polynomials_agree_with_the_resolvent():
    from rcopt.learning.plant_symbol import _Loop, _Mismatch

    w = np.concatenate([[0.0, 1e-3], np.geomspace(0.05, np.pi / 1e-3, 40)])
    mis = _Mismatch(_Loop(LOOP["Kp"], LOOP["Kd"], LOOP["observer_gain"], 1e-3), 0.9)
    zero = np.zeros_like(w)
    for rho in (0.75, 0.9, 1.0, 1.3):
        D, dD, _, _, (n1, _, a1, _) = mis.cells(w, zero, np.full_like(w, rho), zero)
        ref = _mode_response(rho, w) / _mode_response(1.0, w)
        # 2.3e-7 near the Nyquist frequency, where P has a zero close to z = -1, and 3e-10
        # near z = 1, where det(zI - Phi) is small: digits lost to cancellation (the bound
        # adds ROUNDING for them)
        np.testing.assert_allclose(D, ref, rtol=1e-6)
        np.testing.assert_allclose(D[w < 2000], ref[w < 2000], rtol=1e-9)
        np.testing.assert_allclose(n1 / a1, np.abs(_mode_response(1.0, w)), rtol=1e-6)
        assert np.all(dD < 1e-12)  # a point cell has no variation


def test_relative_symbol_is_zero_on_the_model_and_matches_its_closed_form():
    from rcopt.learning.plant_symbol import relative_symbol

    w = np.geomspace(0.1, np.pi / 1e-3, 50)
    for scale, floor in ((1e5 / 2.4**2, None), (0.5, 1e-11)):
        s = relative_symbol(w, 1.0, kappa_scale=scale, kappa_floor=floor, **LOOP)
        np.testing.assert_allclose(s, 0.0, atol=1e-9)
    # closed form: sigma = 1 - (2 Re D - k |D|^2) / (2 - k) from the resolvent's D
    k_w = 0.5 * np.abs(_mode_response(1.0, w)) ** 2 / (np.abs(_mode_response(1.0, w)) ** 2 + 1e-11)
    D = _mode_response(1.3, w) / _mode_response(1.0, w)
    expected = 1.0 - (2 * D.real - k_w * np.abs(D) ** 2) / (2 - k_w)
    got = relative_symbol(w, 1.3, kappa_scale=0.5, kappa_floor=1e-11, **LOOP)
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-12)  # 2e-7 at Nyquist


@pytest.mark.parametrize("rho_range, floor, observer", [
    ((0.9, 1.0), 1e-11, True), ((0.7, 0.8), None, True), ((0.8, 1.0), 1e-11, False)])
def test_relative_symbol_bound_contains_every_sampled_value(rho_range, floor, observer):
    from rcopt.learning.plant_symbol import relative_symbol, relative_symbol_bound

    loop = LOOP if observer else {**LOOP, "observer_gain": None}
    scale = 1.0 if floor is not None else 1e5 / 2.4**2
    b = relative_symbol_bound(**loop, rho_min=rho_range[0], rho_max=rho_range[1],
                              kappa_scale=scale, kappa_floor=floor, accuracy=1e-4)
    assert b.stable and b.refined and b.lower <= b.upper <= b.lower + 1e-4
    rng = np.random.default_rng(3)
    w = np.concatenate([np.linspace(0.0, np.pi / 1e-3, 1001), rng.uniform(0, np.pi / 1e-3, 500),
                        np.geomspace(0.01, 100.0, 200), [b.omega_rad_s]])
    worst = -np.inf
    for rho in np.concatenate([rng.uniform(*rho_range, 6), rho_range, [b.rho]]):
        v = relative_symbol(w, float(rho), kappa_scale=scale, kappa_floor=floor, **loop)
        worst = max(worst, float(np.max(v)))
    assert worst <= b.upper + 1e-12
    assert worst >= b.lower - 1e-9  # the attained value is a value of the symbol


def _frozen_joint_symbol(law, Mn, Mp, kappa_scale, w, gfrac=1.0, eps=None):
    """The 2 x 2 long-horizon symbol L(z) of the law on the frozen joint-space loop (from the
    per-mode responses, the modes of M_p^-1 M_n) and its W-norm weight, per frequency."""
    from scipy.linalg import eigh, sqrtm

    rho, T = eigh(Mn, Mp)  # M_n v = rho M_p v
    T = T / np.sqrt(np.einsum("ij,ik,kj->j", T, Mn, T))  # T^T M_n T = I
    P1 = _mode_response(1.0, w)
    Pr = np.array([_mode_response(r, w) for r in rho])
    out = []
    for k in range(w.size):
        X = T @ np.diag(Pr[:, k]) @ np.linalg.inv(T)
        if law == "gradient":  # L = I - beta conj(P1) T D T^-1 M^-2
            A = np.linalg.matrix_power(np.linalg.inv(Mn), 2)
            L = np.eye(2) - kappa_scale * np.conj(P1[k]) * X @ A
        else:  # L = I - g conj(P1) T D T^-1 (|P1|^2 + eps M^2)^-1
            A = np.linalg.inv(abs(P1[k]) ** 2 * np.eye(2) + eps * Mn @ Mn)
            L = np.eye(2) - gfrac * np.conj(P1[k]) * X @ A
        Wh = np.real(sqrtm(Mn @ A))
        out.append((Wh @ L @ np.linalg.inv(Wh), L, A))
    return rho, P1, out


@pytest.mark.parametrize("law, plant_scale, certified", [
    ("gradient", (1.0, 1.1, 0.95, 1.0), True), ("norm-optimal", (1.0, 1.2, 0.9, 1.1), True),
    ("norm-optimal", (0.4, 0.4, 0.4, 0.4), False)])
def test_the_joint_space_symbol_obeys_the_mode_bound(law, plant_scale, certified):
    """The derivation (module docstring of plant_symbol): where the relative symbol's bound is
    below 1 the coupled 2 x 2 symbol is a contraction in the W-norm at every frequency, with
    at least the stated share of the model's contraction; where it is above 1 the symbol has
    an eigenvalue above 1, the growth per trial the bound reports."""
    from rcopt.learning.plant_symbol import relative_symbol_bound
    from rcopt.plant_ilc import inertia_matrices, inertia_ratio_range

    model = inertia_matrices([5.0, 3.0], [1.0, 1.0], [0.5, 0.5], [2.0, 5.0])
    m1, m2, i1, i2 = plant_scale
    plant = inertia_matrices([5.0 * m1, 3.0 * m2], [1.0, 1.0], [0.5, 0.5], [2.0 * i1, 5.0 * i2])
    rr = inertia_ratio_range(model, [plant])
    c = 1.0  # cos(theta2) = 1: lambda_min(M_n) is smallest there for this arm
    Mn, Mp = model[0] + c * model[1], plant[0] + c * plant[1]
    lam = np.linalg.eigvalsh(Mn)
    w = np.concatenate([np.geomspace(0.05, np.pi / 1e-3, 300), [271.0]])
    if law == "gradient":
        beta = 1.5 * lam[0] ** 2 / 0.01**2  # kappa = 1.5 at the DC gain 1/Kp
        kw = dict(kappa_scale=beta / lam[0] ** 2, kappa_floor=None)
        rho, P1, sym = _frozen_joint_symbol(law, Mn, Mp, beta, w)
    else:
        eps = 1e-12
        kw = dict(kappa_scale=1.0, kappa_floor=eps * lam[0] ** 2)
        rho, P1, sym = _frozen_joint_symbol(law, Mn, Mp, None, w, eps=eps)
    b = relative_symbol_bound(**LOOP, rho_min=rr.rho_min, rho_max=rr.rho_max, accuracy=1e-3,
                              **kw)
    assert b.stable
    k_w = kw["kappa_scale"] * np.abs(P1) ** 2
    if kw["kappa_floor"] is not None:
        k_w = kw["kappa_scale"] * np.abs(P1) ** 2 / (np.abs(P1) ** 2 + kw["kappa_floor"])
    if certified:
        assert b.upper < 1.0 - 1e-3
        for k, (Lw, _, A) in enumerate(sym):
            a = np.linalg.eigvalsh(Mn @ A if law != "gradient" else A)
            a_ratio = (np.linalg.eigvals(A).real.min() / np.linalg.eigvals(A).real.max())
            limit = 1.0 - (1.0 - b.upper) * k_w[k] * (2.0 - k_w[k]) * a_ratio
            assert np.linalg.norm(Lw, 2) ** 2 <= limit + 1e-12, (w[k], a)
    else:
        assert b.lower > 1.0 and b.growth_per_trial is not None
        radius = max(np.max(np.abs(np.linalg.eigvals(L))) for _, L, _ in sym)
        assert radius > 1.0
        assert radius == pytest.approx(b.growth_per_trial, rel=2e-3)


@pytest.mark.parametrize("law, plant_scale", [
    ("gradient", (1.0, 1.1, 0.95, 1.0)), ("gradient", (0.8, 0.8, 0.8, 0.8)),
    ("norm-optimal", (1.0, 1.2, 0.9, 1.1))])
def test_every_step_below_a_proven_bound_contracts(law, plant_scale):
    """The line search's step bound (plant_symbol_analysis(step_range=True)): on the coupled
    2 x 2 symbol, f(beta) = ||L(beta)||_W at each frequency is convex in beta with f(0) = 1,
    so at every intermediate step it lies below the interpolation 1 - t (1 - f(beta_max));
    and the two ends of the gain's range (beta -> 0 and beta_max) bound sigma at every step
    between, so the certificate's contraction holds at every step of (0, beta_max]."""
    from rcopt.learning.plant_symbol import relative_symbol, relative_symbol_bound
    from rcopt.plant_ilc import inertia_matrices, inertia_ratio_range

    model = inertia_matrices([5.0, 3.0], [1.0, 1.0], [0.5, 0.5], [2.0, 5.0])
    m1, m2, i1, i2 = plant_scale
    plant = inertia_matrices([5.0 * m1, 3.0 * m2], [1.0, 1.0], [0.5, 0.5], [2.0 * i1, 5.0 * i2])
    rr = inertia_ratio_range(model, [plant])
    Mn, Mp = model[0] + model[1], plant[0] + plant[1]
    lam = np.linalg.eigvalsh(Mn)[0]
    w = np.concatenate([np.geomspace(0.05, np.pi / 1e-3, 200), [10.0, 271.0]])
    eps = 1e-12
    top = 1.5 * lam**2 / 0.01**2 if law == "gradient" else 1.5  # kappa = 1.5 at DC
    ends = [(top / lam**2, None) if law == "gradient" else (top, eps * lam**2), (0.0, None)]
    bounds = [relative_symbol_bound(**LOOP, rho_min=rr.rho_min, rho_max=rr.rho_max,
                                    kappa_scale=k, kappa_floor=f, accuracy=1e-3)
              for k, f in ends]
    sup_sigma = max(b.upper for b in bounds)
    assert all(b.stable for b in bounds) and sup_sigma < 1.0 - 1e-3

    def symbol(t):
        if law == "gradient":
            return _frozen_joint_symbol(law, Mn, Mp, t * top, w)
        return _frozen_joint_symbol(law, Mn, Mp, None, w, gfrac=t * top, eps=eps)

    rho, P1, at_top = symbol(1.0)
    f_top = np.array([np.linalg.norm(Lw, 2) for Lw, _, _ in at_top])
    assert np.all(f_top < 1.0)
    for t in (0.05, 0.25, 0.5, 0.8):
        _, _, sym = symbol(t)
        f = np.array([np.linalg.norm(Lw, 2) for Lw, _, _ in sym])
        assert np.all(f <= 1.0 - t * (1.0 - f_top) + 1e-12)  # convexity, f(0) = 1
        p = np.abs(P1) ** 2
        k_w = t * top * p / lam**2 if law == "gradient" else t * top * p / (p + eps * lam**2)
        for k, (Lw, _, A) in enumerate(sym):  # the certificate's share, at this step too
            ev = np.linalg.eigvals(A).real
            limit = 1.0 - (1.0 - sup_sigma) * k_w[k] * (2.0 - k_w[k]) * ev.min() / ev.max()
            assert np.linalg.norm(Lw, 2) ** 2 <= limit + 1e-12, (t, w[k])
        # sigma between the ends is below the larger end (monotone in the gain)
        for r in rho:
            kw = (dict(kappa_scale=t * top / lam**2, kappa_floor=None) if law == "gradient"
                  else dict(kappa_scale=t * top, kappa_floor=eps * lam**2))
            mid = relative_symbol(w, float(r), **kw, **LOOP)
            lo_end = relative_symbol(w, float(r), kappa_scale=0.0, kappa_floor=None, **LOOP)
            hi_kw = (dict(kappa_scale=top / lam**2, kappa_floor=None) if law == "gradient"
                     else dict(kappa_scale=top, kappa_floor=eps * lam**2))
            hi_end = relative_symbol(w, float(r), **hi_kw, **LOOP)
            assert np.all(mid <= np.maximum(lo_end, hi_end) + 1e-12)
            assert np.max(mid) <= sup_sigma + 1e-12


def test_the_largest_proven_step_of_painting():
    """largest_proven_step: the bound is proven for every step below it (its analysis holds
    with step_range), a bound a little above the model's own limit is refused, and the range
    condition is at least the fixed step's at every step of the range."""
    from rcopt.learning.plant_symbol import (
        STATUS,
        largest_proven_step,
        plant_symbol_analysis,
        plant_symbol_condition,
    )

    spec = _painting()
    b = largest_proven_step(spec, "gradient")
    assert b.step is not None and 0.5 * b.limit < b.step < b.limit
    assert b.analysis.holds and "every beta in (0, " in b.analysis.kappa_how
    assert "convexity" in b.analysis.reason
    over = plant_symbol_condition(spec, "gradient", step_size=1.05 * b.limit, step_range=True)
    assert over.status == STATUS and not over.holds and "gain reaches 2" in over.reason
    whole = b.analysis.bound.upper
    for t in (0.01, 0.3, 1.0):
        fixed = plant_symbol_analysis(spec, "gradient", step_size=t * b.step)
        assert fixed.holds and fixed.bound.lower <= whole + 1e-12
    with pytest.raises(InputError, match="expected step fractions in"):
        plant_symbol_analysis(spec, "norm-optimal", relaxation=2.0, r=1e-10)
    # a plant 8 x the model: no step along the model's adjoint is proven, however small
    heavy = largest_proven_step(_painting(plant_scale=8.0), "gradient")
    assert heavy.step is None and "however small" in heavy.reason


def test_plant_symbol_condition_of_painting_certifies_and_refuses(tmp_path):
    """The file's plant with the norm-optimal schedule is certified (long-horizon symbol), a
    plant 0.4 x the model with the full step throughout is refused with the growth per trial
    that a simulation of the frozen lifted loop shows (about 1.3, measured in
    docs/learning.md)."""
    import dataclasses

    from rcopt.learning.plant_symbol import STATUS, plant_symbol_condition
    from rcopt.problem import load_problem, problems_dir

    spec = load_problem(problems_dir() / "painting.toml")
    opts = {"q_e": [1.0, 1.0], "r": [1e-12, 1e-12], "s": [0.0, 0.0]}
    ok = plant_symbol_condition(spec, "norm-optimal", relaxation=[1.0, 0.05], **opts)
    assert ok.status == STATUS and ok.holds and ok.scope == "plant of the file"
    assert ok.value < ok.limit == 1.0 - 1e-3
    assert "the finite trial is not covered" in ok.reason
    # the comparison with 1 - margin follows the bound it compares, not the gain after it
    assert re.match(r"sup sigma <= [0-9.]+ < 1 - margin = 0\.999: ", ok.reason), ok.reason
    r = spec.robot
    light = dataclasses.replace(spec, plant=dataclasses.replace(
        spec.plant, masses=tuple(0.4 * m for m in r.masses),
        inertias=tuple(0.4 * i for i in r.inertias)))
    bad = plant_symbol_condition(light, "norm-optimal", relaxation=[1.0], **opts)
    assert bad.status == STATUS and not bad.holds
    growth = bad.details.bound.growth_per_trial
    assert 1.2 < growth < 1.35 and "grows by" in bad.reason
    assert re.match(r"sup sigma <= [0-9.]+ >= 1 - margin = 0\.999: on the plant", bad.reason)
    # a gradient step whose frozen gain reaches 2 at the worst configuration is refused
    big = plant_symbol_condition(spec, "gradient", step_size=2.2 * 2.39853**2 / 0.01**2)
    assert big.status == STATUS and not big.holds and "gain reaches 2" in big.reason
    # weights that differ between joints are outside the derivation: not analysed
    odd = plant_symbol_condition(spec, "norm-optimal", relaxation=[1.0], q_e=[1.0, 2.0],
                                 r=[1e-12, 1e-12], s=[0.0, 0.0])
    assert odd.status == "not analysed" and "differ between joints" in odd.reason


def _painting(law="gradient", plant_scale=None, **ilc):
    """painting.toml with ``[ilc]`` changed and, with ``plant_scale``, a plant whose masses and
    inertias are that multiple of the model's."""
    import dataclasses

    from rcopt.problem import load_problem, problems_dir

    spec = load_problem(problems_dir() / "painting.toml")
    spec = dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc, law=law, **ilc))
    if plant_scale is not None:
        r = spec.robot
        spec = dataclasses.replace(spec, plant=dataclasses.replace(
            spec.plant, masses=tuple(plant_scale * m for m in r.masses),
            inertias=tuple(plant_scale * i for i in r.inertias)))
    return spec


def test_the_trial_cover_contains_the_reference_and_the_tracking_margin():
    """The configurations the plant condition proves (law_comparison.trial_cover): every
    configuration of the reference (on the half-step grid, the RK4 stages), each widened by
    the margin the task box of the URDF certificate allows for the tracking error, and the
    exact range of cos theta2 over that interval; the worst configuration of lambda_min(M_n)
    (theta2 = 0), which painting never visits, is outside it."""
    from rcopt.box_certificate import TASK_BOX_MARGIN_RAD
    from rcopt.law_comparison import trial_cover
    from rcopt.learning.plant_symbol import COVER_MARGIN_RAD, every_configuration, reference_cover
    from rcopt.trial import trial_setup

    setup = trial_setup(_painting())
    c = trial_cover(setup)
    q, dq, _ = setup.reference_half
    assert c.margin_rad == COVER_MARGIN_RAD == TASK_BOX_MARGIN_RAD
    assert np.all(c.contains(q)) and np.all(c.contains(setup.q_r))
    for side in (-1.0, 1.0):  # the tracking margin around every reference configuration
        assert np.all(c.contains(q + side * np.array([0.0, 0.999 * COVER_MARGIN_RAD])))
    between = 0.25 * setup.sample_time_s * np.max(np.abs(dq[:, 1]))
    assert c.theta2_min_rad == pytest.approx(q[:, 1].min() - COVER_MARGIN_RAD - between,
                                             abs=1e-14)
    assert c.theta2_max_rad == pytest.approx(q[:, 1].max() + COVER_MARGIN_RAD + between,
                                             abs=1e-14)
    cos = np.cos(np.linspace(c.theta2_min_rad, c.theta2_max_rad, 100_001))
    assert c.cos_range[0] <= cos.min() <= c.cos_range[0] + 1e-9
    assert c.cos_range[1] - 1e-9 <= cos.max() <= c.cos_range[1]
    assert not np.any(c.contains(np.array([[0.0, 0.0], [1.0, c.theta2_min_rad - 0.05],
                                           [1.0, c.theta2_max_rad + 0.05]])))
    assert every_configuration().cos_range == (-1.0, 1.0)
    with pytest.raises(InputError, match="q_r has shape"):
        reference_cover(q[:, :1], dq[:, :1], 1e-3)


def test_a_gradient_step_refused_at_every_configuration_is_proven_on_the_trials_cover():
    """phi = 1.5 on a plant 0.6 x the model (it converges in simulation, docs/learning.md):
    over every configuration the frozen model's own gain reaches 2.86 (at cos theta2 = 1,
    never visited) and the condition is refused; over the trial's cover its gain is at most
    1.89 and the condition is proven. Independently, the coupled 2 x 2 frozen symbol is a
    W-norm contraction at configurations across the cover, and at cos theta2 = 1 the frozen
    model's own symbol grows: the configuration-wide extreme is what refused it."""
    from rcopt.law_comparison import plant_condition
    from rcopt.learning import operator_norm
    from rcopt.learning.plant_symbol import STATUS
    from rcopt.plant_ilc import inertia_matrices
    from rcopt.simulation import learning_law
    from rcopt.trial import trial_setup

    spec = _painting(step_fraction=1.5, plant_scale=0.6)
    setup = trial_setup(spec)
    law = learning_law(setup, "gradient", backend="vm")
    # the law's beta = phi / ||G||^2 from the power method (as GradientILC.jacobian_norm, to
    # 1 % instead of 0.1 %: the gains below are 6 % and 43 % from 2)
    tm, pt, u0 = law.trial_map, law.point(None), np.zeros((setup.n_steps + 1, 2))
    x = tm.states(pt, u0)
    est = operator_norm(lambda v: tm.jvp_at_states(pt, u0, x, v), lambda w: tm.vjp(pt, u0, w),
                        u0.shape, iterations=30, rtol=1e-2, seed=law.seed)
    beta = 1.5 / est.norm**2
    every = plant_condition(law, setup, step_size=beta, configurations="every")
    trial = plant_condition(law, setup, step_size=beta)
    assert every.status == trial.status == STATUS
    assert not every.holds and "gain reaches 2" in every.reason
    assert trial.holds and trial.value < trial.limit == 1.0 - 1e-3
    assert trial.details.kappa < 2.0 < every.details.kappa
    cover = trial.details.configurations
    assert "first trial (u_l = 0) (largest theta2 error" in cover.label
    assert "model's trial the law linearises around" in cover.label
    assert cover.describe() in trial.reason
    r, p = spec.robot, spec.plant.resolved(spec.robot)
    M0, M1 = inertia_matrices(r.masses, r.lengths, r.com or r.lengths, r.inertias)
    P0, P1 = inertia_matrices(p["masses"], p["lengths"], p["com"], p["inertias"])
    w = np.concatenate([np.geomspace(0.05, np.pi / 1e-3, 150), [0.0]])
    for c in np.linspace(*cover.cos_range, 4):
        _, _, sym = _frozen_joint_symbol("gradient", M0 + c * M1, P0 + c * P1, beta, w)
        assert max(np.linalg.norm(Wl, 2) for Wl, _, _ in sym) <= 1.0 + 1e-9, c
    _, _, sym = _frozen_joint_symbol("gradient", M0 + M1, M0 + M1, beta, w)
    assert max(np.linalg.norm(Wl, 2) for Wl, _, _ in sym) > 1.5


def test_a_norm_optimal_plant_refused_at_every_configuration_is_proven_on_the_trials_cover():
    """The norm-optimal law had the same weakness through the rho range: a plant whose first
    link is 0.3 x the model's (mass and inertia) has rho up to 2.23 at cos theta2 = 1, never
    visited, and is refused over every configuration (g = 1); over the trial's cover rho is at
    most 2.08 (dense sampling of the cover agrees) and the condition is proven (the
    simulator converges, docs/learning.md)."""
    import dataclasses

    from scipy.linalg import eigh

    from rcopt.law_comparison import trial_cover
    from rcopt.learning.plant_symbol import STATUS, plant_symbol_condition, relative_symbol
    from rcopt.plant_ilc import inertia_matrices
    from rcopt.trial import trial_setup

    spec = _painting("norm-optimal", relaxation_final=1.0)
    r = spec.robot
    spec = dataclasses.replace(spec, plant=dataclasses.replace(
        spec.plant, masses=(0.3 * r.masses[0], r.masses[1]),
        inertias=(0.3 * r.inertias[0], r.inertias[1])))
    cover = trial_cover(trial_setup(spec))
    opts = {"q_e": [1.0, 1.0], "r": [1e-12, 1e-12], "s": [0.0, 0.0], "relaxation": [1.0]}
    trial = plant_symbol_condition(spec, "norm-optimal", configurations=cover, **opts)
    assert trial.status == STATUS and trial.holds and trial.value < 1.0 - 1e-3
    rr = trial.details.rho_range
    assert rr.cos_range == cover.cos_range
    p = spec.plant.resolved(r)
    M0, M1 = inertia_matrices(r.masses, r.lengths, r.com or r.lengths, r.inertias)
    P0, P1 = inertia_matrices(p["masses"], p["lengths"], p["com"], p["inertias"])
    rho = np.array([eigh(M0 + c * M1, P0 + c * P1, eigvals_only=True)
                    for c in np.linspace(*cover.cos_range, 401)])
    assert rr.rho_min - 1e-12 <= rho.min() <= rr.rho_min + 1e-12  # exact to rounding
    assert rr.rho_max - 1e-12 <= rho.max() <= rr.rho_max + 1e-12
    # at cos theta2 = 1 (outside the cover) the sampled symbol exceeds 1: no bound over every
    # configuration can hold (plant_symbol_condition without the cover refuses, 6.63)
    outside = float(eigh(M0 + M1, P0 + P1, eigvals_only=True).max())
    assert outside > rr.rho_max + 0.1
    lam = float(np.linalg.eigvalsh(M0 + M1)[0])
    w = np.geomspace(1.0, np.pi / 1e-3, 2000)
    sigma = relative_symbol(w, outside, kappa_scale=1.0, kappa_floor=1e-12 * lam**2, **LOOP)
    assert sigma.max() > 1.0


def test_a_first_trial_that_leaves_the_cover_falls_back_to_every_configuration():
    """A plant 20 x the model tracks so badly that its first trial leaves the reference's
    cover: the condition is then proven over every configuration, and says why."""
    from rcopt.law_comparison import _first_trial_in, trial_cover
    from rcopt.trial import trial_setup

    setup = trial_setup(_painting(plant_scale=20.0))
    c = _first_trial_in(trial_cover(setup), setup)
    assert c.cos_range == (-1.0, 1.0) and c.margin_rad == 0.0
    assert "first trial (u_l = 0) leaves the trial's cover" in c.label


@pytest.mark.slow
def test_the_simulator_follows_the_plant_symbol_verdict():
    """A plant the long-horizon symbol certifies converges without a rise; one it refuses
    grows at about the predicted rate per trial (painting, the norm-optimal law with the full
    step throughout; docs/learning.md's table)."""
    import dataclasses

    from rcopt.law_comparison import plant_condition
    from rcopt.problem import load_problem, problems_dir
    from rcopt.simulation import learning_law, simulate
    from rcopt.trial import trial_setup

    base = load_problem(problems_dir() / "painting.toml")
    base = dataclasses.replace(base, ilc=dataclasses.replace(base.ilc, law="norm-optimal",
                                                             relaxation_final=1.0))
    r = base.robot
    for scale, trials in ((0.55, 30), (0.4, 40)):
        spec = dataclasses.replace(base, plant=dataclasses.replace(
            base.plant, masses=tuple(scale * m for m in r.masses),
            inertias=tuple(scale * i for i in r.inertias)))
        setup = trial_setup(spec)
        law = learning_law(setup, "norm-optimal")
        cond = plant_condition(law, setup)
        rms = simulate(spec, setup=setup, iterations=trials, progress=False, law=law).rms_rad
        if scale == 0.55:
            assert cond.holds and cond.status == "proven (long-horizon symbol)"
            assert np.all(np.diff(rms) < 0) and rms[-1] < 1e-3 * rms[0]
        else:
            assert not cond.holds
            predicted = cond.details.bound.growth_per_trial
            measured = (rms[-1] / rms[-11]) ** 0.1
            assert 1.0 < predicted and measured == pytest.approx(predicted, rel=0.05)


@pytest.mark.slow
def test_the_simulator_follows_the_verdict_on_the_trials_cover():
    """Gradient phi = 1.5 on a plant 0.6 x the model, proven on the trial's cover (refused
    over every configuration): the simulator converges without a rise and its first and last
    trials stay in the cover. A plant 20 x the model (its first trial leaves the cover: every
    configuration is proven instead) is refused, and the simulator diverges. The norm-optimal
    case refused before and proven now converges."""
    from rcopt.errors import DivergenceError
    from rcopt.law_comparison import plant_condition, trial_cover
    from rcopt.simulation import learning_law, simulate
    from rcopt.trial import trial_setup

    for phi, scale in ((1.5, 0.6), (1.0, 20.0)):
        spec = _painting(step_fraction=phi, plant_scale=scale)
        setup = trial_setup(spec)
        law = learning_law(setup, "gradient")
        cond = plant_condition(law, setup)
        try:
            sim = simulate(spec, setup=setup, iterations=40, progress=False, law=law)
            rms, diverged = sim.rms_rad, False
        except DivergenceError as err:
            sim, rms, diverged = None, err.result.rms_rad, True  # type: ignore[attr-defined]
        if scale == 0.6:
            assert cond.holds and cond.details.configurations.cos_range != (-1.0, 1.0)
            assert not diverged and np.all(np.diff(rms) < 0) and rms[-1] < 0.5 * rms[0]
            cover = trial_cover(setup)
            assert np.all(cover.contains(sim.first.q)) and np.all(cover.contains(sim.last.q))
        else:
            assert not cond.holds and cond.details.configurations.cos_range == (-1.0, 1.0)
            assert diverged or rms[-1] > 10.0 * rms.min()
    # the norm-optimal law with g = 1 on a plant whose first link is 0.3 x the model's:
    # refused over every configuration, proven on the trial's cover; it converges
    import dataclasses

    spec = _painting("norm-optimal", relaxation_final=1.0)
    r = spec.robot
    spec = dataclasses.replace(spec, plant=dataclasses.replace(
        spec.plant, masses=(0.3 * r.masses[0], r.masses[1]),
        inertias=(0.3 * r.inertias[0], r.inertias[1])))
    setup = trial_setup(spec)
    law = learning_law(setup, "norm-optimal")
    assert plant_condition(law, setup).holds
    assert not plant_condition(law, setup, configurations="every").holds
    rms = simulate(spec, setup=setup, iterations=40, progress=False, law=law).rms_rad
    assert np.all(np.diff(rms) < 0) and rms[-1] < 1e-3 * rms[0]


def test_plant_condition_keeps_the_lanczos_estimate_as_a_method():
    """``method="lanczos"`` is the matrix-free estimate at the trial's size (status
    "estimated"); the default is the proven long-horizon symbol (same law, same setup)."""
    import dataclasses

    from rcopt.law_comparison import plant_condition
    from rcopt.problem import load_problem, problems_dir
    from rcopt.simulation import learning_law
    from rcopt.trial import trial_setup

    spec = load_problem(problems_dir() / "painting.toml")
    spec = dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc, law="norm-optimal"))
    setup = trial_setup(spec, None, 0.05)
    law = learning_law(setup, "norm-optimal", backend="vm")
    est = plant_condition(law, setup, backend="vm", method="lanczos", lanczos_steps=10)
    sym = plant_condition(law, setup, backend="vm")
    assert est.status == "estimated" and "Lanczos" in est.reason
    assert sym.status == "proven (long-horizon symbol)" and sym.holds
    with pytest.raises(InputError, match="method"):
        plant_condition(law, setup, method="svd")


@pytest.mark.slow
def test_verify_checks_a_gradient_step_of_one_and_a_half_on_the_plant_it_converges_on():
    """painting with the gradient law, phi = 1.5 and a plant 0.6 x the model (200 trials
    without a rise, docs/learning.md): every condition rcopt verify checks holds, the model's
    step bound (estimated, 100 power iterations: Kuczynski-Wozniakowski factor 1.12; 1.49
    after 30 would put it at 2.24 > 2) and the plant's (proven on the trial's cover)."""
    from rcopt.law_comparison import MODEL_CHECK_ITERATIONS, law_conditions
    from rcopt.learning import power_method_upper_factor
    from rcopt.trial import trial_setup

    spec = _painting(step_fraction=1.5, plant_scale=0.6)
    setup = trial_setup(spec)
    cond = law_conditions(spec, setup=setup)
    model, plant = cond.conditions
    assert model.status == "estimated" and model.holds and model.value < 2.0
    assert plant.status == "proven (long-horizon symbol)" and plant.holds
    assert cond.holds
    m = 2 * (setup.n_steps + 1)
    assert 1.5 * power_method_upper_factor(m, 29, 1e-3) > 2.0  # 30 iterations: refused
    assert 1.5 * power_method_upper_factor(m, MODEL_CHECK_ITERATIONS - 1, 1e-3) < 2.0


def test_the_cover_contains_a_configuration_with_its_radius_exactly():
    """ConfigurationCover.contains with a radius: every theta2 within it must be covered
    (the exact range of cos over the interval), including where cos has its extremum
    inside the interval; against dense sampling."""
    from rcopt.learning.plant_symbol import ConfigurationCover

    c = ConfigurationCover(theta2_min_rad=-0.5, theta2_max_rad=0.3, cos_range=(0.877, 0.99),
                           margin_rad=0.0, label="test")
    rng = np.random.default_rng(7)
    th = np.concatenate([rng.uniform(-1.0, 1.0, 400), [0.0, 0.05, -0.2]])
    q = np.stack([np.zeros_like(th), th], axis=1)
    for r in (0.0, 0.02, 0.2):
        got = c.contains(q, r)
        dense = np.cos(th[:, None] + np.linspace(-r, r, 2001)[None])
        want = (dense.min(axis=1) >= 0.877 - 1e-12) & (dense.max(axis=1) <= 0.99 + 1e-12)
        np.testing.assert_array_equal(got, want)
    # both ends of [-0.2, 0.2] are covered, its inside is not: cos reaches 1 at theta2 = 0
    assert c.contains(np.array([[0.0, -0.2], [0.0, 0.2]])).all()
    assert not c.contains(np.array([0.0, 0.0]), 0.2)
    with pytest.raises(InputError, match="radius_rad"):
        c.contains(q, -1.0)
