"""Tests of rcopt.corrections: the CasADi-derived corrections against the ERRATA's closed forms
(Section 4), the constraints they were derived from, the recursion, and the quintic correction
against the ERRATA's own 6N-unknown formulation solved densely with numpy."""

from __future__ import annotations

import doctest

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from rcopt import corrections
from rcopt.corrections import (
    correction_functions,
    derive_correction,
    paper_correction,
    polynomial_derivative_at,
    quintic_correction,
    solve_block_tridiagonal,
)

RNG_SEED = 20261213
s = sp.Symbol("s")


def _coeffs(expr: sp.Expr, n: int = 7) -> list[sp.Expr]:
    poly = sp.Poly(sp.expand(expr), s)
    return [sp.simplify(poly.coeff_monomial(s**j)) for j in range(n)]


def _derived_coeffs(fn: corrections.CorrectionFunction, values: dict) -> np.ndarray:
    args = [values[name] for name in fn.input_names]
    return np.asarray(fn.function(*args)).ravel()


def test_first_correction_equals_errata_closed_form():
    # ERRATA 4, part 1 / [1] Eq. (34): kappa_1 = (Q0/2) s^2 (s-1)^3
    q0 = sp.Symbol("Q0")
    closed = _coeffs(q0 / 2 * s**2 * (s - 1) ** 3)
    fn = correction_functions().first
    expected = np.array([[float(c.coeff(q0))] for c in closed])
    np.testing.assert_allclose(fn.gain, expected, atol=1e-14)
    assert fn.degree == 5


def test_middle_correction_equals_errata_closed_form():
    # ERRATA 4, part 2: kappa_m = a_m s^3 (s-1)^3, a_m = (P3hat - P3hat_prev - k3hat_prev)/6
    p_prev, p_this, k_prev = sp.symbols("P3hat_prev P3hat k3hat_prev")
    a = (p_this - p_prev - k_prev) / 6
    closed = _coeffs(a * s**3 * (s - 1) ** 3)
    fn = correction_functions().middle
    syms = [p_prev, p_this, k_prev]
    expected = np.array([[float(sp.diff(c, x)) for x in syms] for c in closed])
    np.testing.assert_allclose(fn.gain, expected, atol=1e-14)


def test_last_correction_equals_errata_closed_form():
    # ERRATA 4, part 3: kappa_N = s^3 (s-1)^2 [(F/6)(1-s) - (QN/2) s],
    # F = P3hat_prev + k3hat_prev - P3hat; and its factored form.
    p_prev, p_this, k_prev, qn = sp.symbols("P3hat_prev P3hat k3hat_prev QN")
    f = p_prev + k_prev - p_this
    closed_expr = s**3 * (s - 1) ** 2 * (f / 6 * (1 - s) - qn / 2 * s)
    factored = -(3 * qn + f) / 6 * s**3 * (s - 1) ** 2 * (s - f / (3 * qn + f))
    assert sp.simplify(closed_expr - factored) == 0
    closed = _coeffs(closed_expr)
    fn = correction_functions().last
    syms = [p_prev, p_this, k_prev, qn]
    expected = np.array([[float(sp.diff(c, x)) for x in syms] for c in closed])
    np.testing.assert_allclose(fn.gain, expected, atol=1e-14)


def test_single_segment_correction_equals_errata_closed_form():
    # ERRATA 4, N = 1: kappa = s^2 (s-1)^2 (Q0 s - Q0 - QN s)/2
    q0, qn = sp.symbols("Q0 QN")
    closed = _coeffs(s**2 * (s - 1) ** 2 * (q0 * s - q0 - qn * s) / 2)
    fn = correction_functions().single
    expected = np.array([[float(sp.diff(c, x)) for x in (q0, qn)] for c in closed])
    np.testing.assert_allclose(fn.gain, expected, atol=1e-14)


def test_errata_side_effects_of_first_correction():
    # ERRATA 4: kappa_1'''(1) = 3 Q0 (the "3Q0" of Eq. 36) and kappa_1'''(0) = 9 Q0
    c = correction_functions().first.gain * 1.7  # Q0 = 1.7
    assert polynomial_derivative_at(c, 3, 1.0)[0, 0] == pytest.approx(3 * 1.7, abs=1e-13)
    assert polynomial_derivative_at(c, 3, 0.0)[0, 0] == pytest.approx(9 * 1.7, abs=1e-13)


@pytest.mark.parametrize("name", ["first", "middle", "last", "single"])
def test_derived_corrections_meet_their_constraints(name):
    rng = np.random.default_rng(RNG_SEED)
    fn = getattr(correction_functions(), name)
    values = {n: float(v) for n, v in zip(fn.input_names, rng.normal(size=4), strict=False)}
    c = _derived_coeffs(fn, values).reshape(-1, 1)

    def d(order, at):
        return float(polynomial_derivative_at(c, order, at)[0, 0])

    assert d(0, 0.0) == pytest.approx(0, abs=1e-14)
    assert d(1, 0.0) == pytest.approx(0, abs=1e-14)
    assert d(0, 1.0) == pytest.approx(0, abs=1e-13)
    assert d(1, 1.0) == pytest.approx(0, abs=1e-13)
    q0, qn = values.get("Q0", 0.0), values.get("QN", 0.0)
    assert d(2, 0.0) == pytest.approx(-q0, abs=1e-13)
    assert d(2, 1.0) == pytest.approx(-qn, abs=1e-13)
    if name in ("middle", "last"):
        jump = values["P3hat_prev"] + values["k3hat_prev"] - values["P3hat"]
        assert d(3, 0.0) == pytest.approx(jump, abs=1e-13)


def test_correction_functions_are_named_and_cached():
    fns = correction_functions()
    assert fns is correction_functions()
    assert fns.first.function.name() == "kappa_first"
    assert fns.last.function.name_in() == ["P3hat_prev", "P3hat", "k3hat_prev", "QN"]
    assert fns.last.function.name_out() == ["c"]


def test_derive_correction_rejects_wrong_or_dependent_conditions():
    with pytest.raises(ValueError, match="conditions for"):
        derive_correction("x", 6, [], [(0, 0.0, 0.0)] * 6)
    # jerk continuity at both ends of a sextic: 8 conditions for 7 unknowns (ERRATA 4)
    with pytest.raises(ValueError, match="conditions for"):
        derive_correction("x", 6, [], [(k, e, 0.0) for k in range(4) for e in (0.0, 1.0)])
    with pytest.raises(ValueError, match="rank"):
        derive_correction("x", 1, [], [(0, 0.0, 0.0), (0, 0.0, 1.0)])


def test_uniform_recursion_is_errata_a_m():
    # ERRATA 4: a_1 := Q0/2, a_m = J_{m-1}/6 - a_{m-1} with J_k = Phat'''_{k+1} - Phat'''_k,
    # kappa_m = a_m s^3 (s-1)^3 for m = 2..N-1 (1-based); equal h.
    rng = np.random.default_rng(RNG_SEED)
    n_seg, h = 7, 0.4
    dddp = [rng.normal(size=(1, 1)) for _ in range(n_seg)]
    ddp0, ddpt = rng.normal(size=(1, 1)), rng.normal(size=(1, 1))
    kappa = paper_correction([h] * n_seg, ddp0, ddpt, dddp)
    phat = [h**3 * float(d[0, 0]) for d in dddp]
    a = float(h**2 * ddp0[0, 0]) / 2
    for m in range(1, n_seg - 1):
        a = (phat[m] - phat[m - 1]) / 6 - a
        expected = np.array([0, 0, 0, -a, 3 * a, -3 * a, a])
        np.testing.assert_allclose(kappa[m][:, 0], expected, atol=1e-12)


def _errata_quintic_system(h, ddp0, ddpt, dddp):
    """ERRATA 4's clean formulation: 6N power-basis unknowns, one dense numpy solve."""
    n = len(h)
    rows, rhs = [], []

    def row(m, order, at, scale):
        r = np.zeros(6 * n)
        for j in range(order, 6):
            r[6 * m + j] = np.prod(np.arange(j - order + 1, j + 1)) * at ** (j - order) / scale
        return r

    for m in range(n):  # kappa_k(0) = kappa_k(1) = 0
        rows += [row(m, 0, 0.0, 1.0), row(m, 0, 1.0, 1.0)]
        rhs += [0.0, 0.0]
    for k in range(1, n):
        for order in (1, 2, 3, 4):
            rows.append(
                row(k, order, 0.0, h[k] ** order) - row(k - 1, order, 1.0, h[k - 1] ** order)
            )
            rhs.append(-(dddp[k] - dddp[k - 1]) if order == 3 else 0.0)
    rows += [row(0, 1, 0.0, h[0]), row(n - 1, 1, 1.0, h[-1])]
    rhs += [0.0, 0.0]
    rows += [row(0, 2, 0.0, h[0] ** 2), row(n - 1, 2, 1.0, h[-1] ** 2)]
    rhs += [-ddp0, -ddpt]
    a = np.array(rows)
    assert np.linalg.matrix_rank(a) == 6 * n
    return np.linalg.solve(a, np.array(rhs)).reshape(n, 6)


def test_quintic_correction_equals_errata_dense_formulation():
    rng = np.random.default_rng(RNG_SEED)
    for n_seg in (1, 2, 5, 12):
        h = rng.uniform(0.05, 1.0, n_seg)
        dddp = rng.normal(size=n_seg) * 10
        ddp0, ddpt = rng.normal(), rng.normal()
        ours = quintic_correction(
            list(h), np.array([[ddp0]]), np.array([[ddpt]]), [np.array([[v]]) for v in dddp]
        )
        ours = np.array([c[:6, 0] for c in ours])
        ref = _errata_quintic_system(h, ddp0, ddpt, dddp)
        np.testing.assert_allclose(ours, ref, atol=1e-9 * max(1.0, np.max(np.abs(ref))))


def test_block_tridiagonal_solver_matches_dense_solve_numeric_and_symbolic():
    rng = np.random.default_rng(RNG_SEED)
    n, b, cols = 6, 2, 3
    lower = [rng.normal(size=(b, b)) for _ in range(n)]
    upper = [rng.normal(size=(b, b)) for _ in range(n)]
    diag = [rng.normal(size=(b, b)) + 6 * np.eye(b) for _ in range(n)]
    rhs = [rng.normal(size=(b, cols)) for _ in range(n)]
    dense = np.zeros((n * b, n * b))
    for i in range(n):
        dense[i * b : (i + 1) * b, i * b : (i + 1) * b] = diag[i]
        if i > 0:
            dense[i * b : (i + 1) * b, (i - 1) * b : i * b] = lower[i]
        if i < n - 1:
            dense[i * b : (i + 1) * b, (i + 1) * b : (i + 2) * b] = upper[i]
    ref = np.linalg.solve(dense, np.vstack(rhs))
    ours = np.vstack(solve_block_tridiagonal(lower, diag, upper, rhs))
    np.testing.assert_allclose(ours, ref, atol=1e-12)
    # symbolic right-hand side: the same elimination as a CasADi expression
    r_sym = ca.SX.sym("r", n * b, cols)
    x_sym = solve_block_tridiagonal(
        [ca.DM(m) for m in lower],
        [ca.DM(m) for m in diag],
        [ca.DM(m) for m in upper],
        [r_sym[i * b : (i + 1) * b, :] for i in range(n)],
    )
    f = ca.Function("f", [r_sym], [ca.vertcat(*x_sym)])
    np.testing.assert_allclose(np.asarray(f(np.vstack(rhs))), ref, atol=1e-12)


def test_paper_correction_symbolic_equals_numeric():
    rng = np.random.default_rng(RNG_SEED)
    n_seg = 5
    h_num = rng.uniform(0.2, 1.0, n_seg)
    dddp = [rng.normal(size=(1, 2)) for _ in range(n_seg)]
    ddp0, ddpt = rng.normal(size=(1, 2)), rng.normal(size=(1, 2))
    num = paper_correction(list(h_num), ddp0, ddpt, dddp)
    h_sym = ca.SX.sym("h", n_seg)
    sym = paper_correction(
        [h_sym[i] for i in range(n_seg)], ca.DM(ddp0), ca.DM(ddpt), [ca.DM(d) for d in dddp]
    )
    f = ca.Function("f", [h_sym], [ca.vertcat(*sym)])
    np.testing.assert_allclose(np.asarray(f(h_num)), np.vstack(num), rtol=1e-12, atol=1e-12)


def test_docstring_examples_run():
    result = doctest.testmod(corrections, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0


def test_printed_eq36_is_right_only_for_the_second_segment():
    # ERRATA 4: "3 Q0" in Eq. (36) is kappahat_1'''(1); from the third segment on it must be
    # 6 a_{m-1}. The printed form leaves jerk jumps that the corrected recursion removes.
    rng = np.random.default_rng(RNG_SEED)
    n_seg, h = 6, 1.0
    phat = rng.normal(size=n_seg)
    q0 = 0.8
    ours = paper_correction(
        [h] * n_seg, np.array([[q0]]), np.array([[0.3]]), [np.array([[v]]) for v in phat]
    )
    a_ours = [-float(c[3, 0]) for c in ours[1:-1]]  # kappa_m = a_m s^3 (s-1)^3
    a_printed = [(phat[m] - phat[m - 1] - 3 * q0) / 6 for m in range(1, n_seg - 1)]
    assert a_ours[0] == pytest.approx(a_printed[0], abs=1e-14)
    assert abs(a_ours[1] - a_printed[1]) > 1e-3

    def jerk_jump(coeffs, m):  # at the knot between segments m-1 and m (normalised, h = 1)
        left = phat[m - 1] + float(polynomial_derivative_at(coeffs[m - 1], 3, 1.0)[0, 0])
        right = phat[m] + float(polynomial_derivative_at(coeffs[m], 3, 0.0)[0, 0])
        return right - left

    printed = [ours[0]] + [
        a * np.array([[0, 0, 0, -1, 3, -3, 1]], dtype=float).T for a in a_printed
    ]
    assert abs(jerk_jump(ours, 2)) < 1e-12
    assert abs(jerk_jump(printed, 2)) > 1e-3
