"""Tests of rcopt.dynamics: against an independent sympy Lagrange derivation, the paper's and
ERRATA's closed forms, and the invariants of rigid-body dynamics."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from rcopt import dynamics
from rcopt.errors import InputError

RNG_SEED = 20261213


def _random_params(rng: np.random.Generator, n: int) -> dict:
    return dict(
        masses=rng.uniform(0.5, 6.0, n),
        lengths=rng.uniform(0.3, 1.5, n),
        com=rng.uniform(0.05, 1.2, n),
        inertias=rng.uniform(0.0, 3.0, n),
        gravity=9.81,
    )


@functools.lru_cache(maxsize=8)
def _sympy_lagrange(n: int, moving_base: bool):
    """Independent derivation: L = T - V in sympy, Euler-Lagrange by differentiating in time.

    Returns a lambdified function (q, dq, ddq, base, m, l, lc, I, g) -> tau, where base =
    (theta0, dtheta0, ddtheta0, ddx_b, ddz_b); the base position itself never matters.
    """
    t = sp.Symbol("t")
    qf = [sp.Function(f"q{i}")(t) for i in range(n)]
    th0 = sp.Function("th0")(t) if moving_base else sp.Integer(0)
    xb = sp.Function("xb")(t) if moving_base else sp.Integer(0)
    zb = sp.Function("zb")(t) if moving_base else sp.Integer(0)
    m = sp.symbols(f"m0:{n}")
    ll = sp.symbols(f"l0:{n}")
    lc = sp.symbols(f"lc0:{n}")
    inertia = sp.symbols(f"I0:{n}")
    g = sp.Symbol("g")
    T = 0
    V = 0
    jx, jy = xb, zb
    phi = th0
    for i in range(n):
        phi = phi + qf[i]
        cx = jx + lc[i] * sp.cos(phi)
        cy = jy + lc[i] * sp.sin(phi)
        T += sp.Rational(1, 2) * m[i] * (sp.diff(cx, t) ** 2 + sp.diff(cy, t) ** 2)
        T += sp.Rational(1, 2) * inertia[i] * sp.diff(phi, t) ** 2
        V += m[i] * g * cy
        jx = jx + ll[i] * sp.cos(phi)
        jy = jy + ll[i] * sp.sin(phi)
    L = T - V
    tau = [sp.diff(sp.diff(L, sp.diff(qi, t)), t) - sp.diff(L, qi) for qi in qf]
    # Replace the time functions and their derivatives by plain symbols.
    q = sp.symbols(f"qs0:{n}")
    dq = sp.symbols(f"dqs0:{n}")
    ddq = sp.symbols(f"ddqs0:{n}")
    b = sp.symbols("b0:5")
    subs = {}
    for i in range(n):
        subs[sp.diff(qf[i], t, 2)] = ddq[i]
        subs[sp.diff(qf[i], t)] = dq[i]
    if moving_base:
        subs[sp.diff(th0, t, 2)] = b[2]
        subs[sp.diff(th0, t)] = b[1]
        subs[sp.diff(xb, t, 2)] = b[3]
        subs[sp.diff(zb, t, 2)] = b[4]
    vxb, vzb = sp.symbols("vxb vzb")
    tau = [e.subs(subs) for e in tau]
    if moving_base:
        tau = [sp.expand(e.subs({sp.diff(xb, t): vxb, sp.diff(zb, t): vzb})) for e in tau]
    subs2 = {qf[i]: q[i] for i in range(n)}
    if moving_base:
        subs2[th0] = b[0]
    tau = [e.subs(subs2) for e in tau]
    if moving_base:  # the base's velocity and position must have dropped out
        free = set().union(*(e.free_symbols for e in tau))
        assert not free & {vxb, vzb}
        assert not any(e.has(xb) or e.has(zb) for e in tau)
    return sp.lambdify((q, dq, ddq, b, m, ll, lc, inertia, g), tau, "numpy")


@pytest.mark.parametrize("n", [1, 2, 3])
def test_matches_sympy_lagrange_fixed_base(n):
    rng = np.random.default_rng(RNG_SEED + n)
    ref = _sympy_lagrange(n, False)
    for _ in range(5):
        p = _random_params(rng, n)
        arm = dynamics.planar_arm(**p)
        q, dq, ddq = (rng.uniform(-np.pi, np.pi, n) for _ in range(3))
        args = (p["masses"], p["lengths"], p["com"], p["inertias"], p["gravity"])
        tau_ref = np.array(ref(q, dq, ddq, np.zeros(5), *args), dtype=float)
        M = np.asarray(arm.M(q))
        C = np.asarray(arm.C(q, dq))
        g = np.asarray(arm.g(q)).ravel()
        # M from the part of tau linear in ddq; g at rest; C dq as the rest.
        zero = np.zeros(n)
        g_ref = np.array(ref(q, zero, zero, np.zeros(5), *args), dtype=float)
        M_ref = np.column_stack(
            [np.array(ref(q, zero, e, np.zeros(5), *args), dtype=float) - g_ref for e in np.eye(n)]
        )
        Cdq_ref = np.array(ref(q, dq, zero, np.zeros(5), *args), dtype=float) - g_ref
        scale = max(1.0, np.abs(tau_ref).max())
        np.testing.assert_allclose(M, M_ref, atol=1e-10 * scale, rtol=0)
        np.testing.assert_allclose(C @ dq, Cdq_ref, atol=1e-10 * scale, rtol=0)
        np.testing.assert_allclose(g, g_ref, atol=1e-10 * scale, rtol=0)
        tau = np.asarray(arm.inverse_dynamics(q, dq, ddq)).ravel()
        np.testing.assert_allclose(tau, tau_ref, atol=1e-10 * scale, rtol=0)


def test_christoffel_matrix_matches_sympy():
    """C itself, not only C dq: the Christoffel symbols of sympy's M."""
    rng = np.random.default_rng(RNG_SEED)
    n = 3
    p = _random_params(rng, n)
    arm = dynamics.planar_arm(**p)
    q = sp.symbols("q0:3")
    dq = sp.symbols("dq0:3")
    # M from the fixed-base kinetic energy, derived in sympy.
    phi = 0
    jx = jy = 0
    T = 0
    for i in range(n):
        phi = phi + q[i]
        cx = jx + p["com"][i] * sp.cos(phi)
        cy = jy + p["com"][i] * sp.sin(phi)
        vx = sum(sp.diff(cx, q[j]) * dq[j] for j in range(n))
        vy = sum(sp.diff(cy, q[j]) * dq[j] for j in range(n))
        w = sum(dq[: i + 1])
        T += sp.Rational(1, 2) * p["masses"][i] * (vx**2 + vy**2)
        T += sp.Rational(1, 2) * p["inertias"][i] * w**2
        jx = jx + p["lengths"][i] * sp.cos(phi)
        jy = jy + p["lengths"][i] * sp.sin(phi)
    M = sp.hessian(T, dq)
    C = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            C[k, j] = sum(
                sp.Rational(1, 2)
                * (sp.diff(M[k, j], q[i]) + sp.diff(M[k, i], q[j]) - sp.diff(M[i, j], q[k]))
                * dq[i]
                for i in range(n)
            )
    Cf = sp.lambdify((q, dq), C, "numpy")
    for _ in range(5):
        qv, dqv = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
        np.testing.assert_allclose(
            np.asarray(arm.C(qv, dqv)), np.array(Cf(qv, dqv), dtype=float), atol=1e-10, rtol=0
        )


def test_moving_base_matches_sympy_lagrange():
    rng = np.random.default_rng(RNG_SEED + 7)
    ref = _sympy_lagrange(2, True)
    for _ in range(5):
        p = _random_params(rng, 2)
        arm = dynamics.planar_arm(**p)
        q, dq, ddq = (rng.uniform(-np.pi, np.pi, 2) for _ in range(3))
        base = rng.uniform(-2, 2, 5)
        args = (p["masses"], p["lengths"], p["com"], p["inertias"], p["gravity"])
        tau_ref = np.array(ref(q, dq, ddq, base, *args), dtype=float)
        tau = np.asarray(arm.inverse_dynamics_base(q, dq, ddq, base)).ravel()
        np.testing.assert_allclose(tau, tau_ref, atol=1e-10 * max(1, abs(tau_ref).max()), rtol=0)
        ddq_back = np.asarray(arm.forward_dynamics_base(q, dq, tau, base)).ravel()
        np.testing.assert_allclose(ddq_back, ddq, atol=1e-9, rtol=0)


def test_point_mass_model_reproduces_eq3_and_eq5():
    """Eq. (3) and Eq. (5) of [1] (correct as printed, ERRATA 1a), and ERRATA's C."""
    m1, m2, l1, l2, g = 5.0, 3.0, 1.0, 0.7, 9.81
    arm = dynamics.planar_arm(
        masses=[m1, m2], lengths=[l1, l2], com=[l1, l2], inertias=[0, 0], gravity=g
    )
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(10):
        t1, t2, d1, d2 = rng.uniform(-3, 3, 4)
        c2 = np.cos(t2)
        M3 = np.array(
            [
                [
                    l2**2 * m2 + 2 * l1 * l2 * m2 * c2 + l1**2 * (m1 + m2),
                    l2**2 * m2 + l1 * l2 * m2 * c2,
                ],
                [l2**2 * m2 + l1 * l2 * m2 * c2, l2**2 * m2],
            ]
        )
        g5 = np.array(
            [
                m2 * l2 * g * np.cos(t1 + t2) + (m1 + m2) * l1 * g * np.cos(t1),
                m2 * l2 * g * np.cos(t1 + t2),
            ]
        )
        h = m2 * l1 * l2 * np.sin(t2)
        C_errata = h * np.array([[-d2, -(d1 + d2)], [d1, 0.0]])
        np.testing.assert_allclose(np.asarray(arm.M([t1, t2])), M3, atol=1e-12)
        np.testing.assert_allclose(np.asarray(arm.g([t1, t2])).ravel(), g5, atol=1e-12)
        np.testing.assert_allclose(np.asarray(arm.C([t1, t2], [d1, d2])), C_errata, atol=1e-12)


def test_table1_inertias_give_errata_1b_matrix():
    arm = dynamics.planar_arm(masses=[5, 3], lengths=[1, 1], com=[1, 1], inertias=[2, 5])
    for t2 in np.linspace(-3, 3, 7):
        c2 = np.cos(t2)
        np.testing.assert_allclose(
            np.asarray(arm.M([0.4, t2])), [[18 + 6 * c2, 8 + 3 * c2], [8 + 3 * c2, 8]], atol=1e-12
        )


@pytest.mark.parametrize("n", [1, 2, 4])
def test_invariants(n):
    """M symmetric positive definite; Mdot - 2C skew-symmetric; forward(inverse) = identity."""
    rng = np.random.default_rng(RNG_SEED + 10 * n)
    for _ in range(10):
        arm = dynamics.planar_arm(**_random_params(rng, n))
        q, dq, ddq = (rng.uniform(-np.pi, np.pi, n) for _ in range(3))
        M = np.asarray(arm.M(q))
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0
        N = np.asarray(arm.Mdot(q, dq)) - 2 * np.asarray(arm.C(q, dq))
        np.testing.assert_allclose(N + N.T, 0, atol=1e-10 * max(1, abs(M).max()))
        # Mdot against a central finite difference along the motion.
        eps = 1e-6
        fd = (np.asarray(arm.M(q + eps * dq)) - np.asarray(arm.M(q - eps * dq))) / (2 * eps)
        np.testing.assert_allclose(np.asarray(arm.Mdot(q, dq)), fd, atol=1e-6 * abs(M).max())
        tau = arm.inverse_dynamics(q, dq, ddq)
        np.testing.assert_allclose(
            np.asarray(arm.forward_dynamics(q, dq, tau)).ravel(), ddq, atol=1e-9
        )
        Minv = np.asarray(arm.Minv(q))
        np.testing.assert_allclose(Minv @ M, np.eye(n), atol=1e-9)


def test_moving_base_at_rest_equals_fixed_base():
    rng = np.random.default_rng(RNG_SEED)
    arm = dynamics.planar_arm(**_random_params(rng, 3))
    q, dq, ddq = (rng.uniform(-2, 2, 3) for _ in range(3))
    np.testing.assert_allclose(
        np.asarray(arm.inverse_dynamics_base(q, dq, ddq, np.zeros(5))),
        np.asarray(arm.inverse_dynamics(q, dq, ddq)),
        atol=1e-12,
    )


def test_vertical_vibration_scales_gravity():
    """ERRATA 1c: vertical base acceleration enters as g -> g + z_b''."""
    p = dict(masses=[5, 3], lengths=[1, 1], com=[0.6, 0.4], inertias=[0.3, 0.2])
    arm = dynamics.planar_arm(**p, gravity=9.81)
    heavy = dynamics.planar_arm(**p, gravity=9.81 + 0.5)
    q = [0.3, -0.7]
    base = [0, 0, 0, 0, 0.5]
    np.testing.assert_allclose(
        np.asarray(arm.inverse_dynamics_base(q, [0, 0], [0, 0], base)),
        np.asarray(heavy.g(q)),
        atol=1e-12,
    )


def test_frictionless_arm_conserves_energy():
    rng = np.random.default_rng(RNG_SEED)
    arm = dynamics.planar_arm(**_random_params(rng, 3))
    fd = arm.forward_dynamics

    def rhs(_t, x):
        q, dq = x[:3], x[3:]
        return np.concatenate([dq, np.asarray(fd(q, dq, np.zeros(3))).ravel()])

    x0 = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)])
    sol = solve_ivp(rhs, (0, 3), x0, method="DOP853", rtol=1e-11, atol=1e-11, dense_output=True)
    assert sol.success
    E = []
    for x in sol.sol(np.linspace(0, 3, 50)).T:
        T, V = arm.energy(x[:3], x[3:])
        E.append(float(T) + float(V))
    E = np.asarray(E)
    T0 = float(arm.energy(x0[:3], x0[3:])[0])
    assert np.ptp(E) < 1e-8 * max(1.0, abs(E).max(), T0)


def test_friction_enters_inverse_and_forward_dynamics():
    from rcopt.friction import JointFriction

    fr = [JointFriction(coulomb_torque=0.5, viscous_coefficient=0.1, smoothing_velocity=0.01)] * 2
    arm = dynamics.planar_arm(masses=[5, 3], lengths=[1, 1], friction=fr)
    bare = dynamics.planar_arm(masses=[5, 3], lengths=[1, 1])
    q, dq, ddq = [0.2, 0.4], [1.0, -2.0], [0.3, 0.1]
    diff = np.asarray(arm.inverse_dynamics(q, dq, ddq)) - np.asarray(
        bare.inverse_dynamics(q, dq, ddq)
    )
    expected = 0.5 * np.tanh(np.array(dq) / 0.01) + 0.1 * np.array(dq)
    np.testing.assert_allclose(diff.ravel(), expected, atol=1e-12)
    np.testing.assert_allclose(np.asarray(arm.f(dq)).ravel(), expected, atol=1e-12)


def test_functions_are_named_with_named_ports():
    arm = dynamics.planar_arm(masses=[5, 3], lengths=[1, 1])
    for name, fun in arm.functions().items():
        assert fun.name() == name
    assert arm.inverse_dynamics.name_in() == ["q", "dq", "ddq"]
    assert arm.forward_dynamics.name_out() == ["ddq"]
    assert arm.inverse_dynamics_base.name_in() == ["q", "dq", "ddq", "base"]


def test_kinematics():
    arm = dynamics.planar_arm(masses=[1, 1], lengths=[1.0, 0.5])
    np.testing.assert_allclose(np.asarray(arm.tip([0, 0])).ravel(), [1.5, 0], atol=1e-14)
    np.testing.assert_allclose(
        np.asarray(arm.tip([np.pi / 2, -np.pi / 2])).ravel(), [0.5, 1.0], atol=1e-14
    )
    P = np.asarray(arm.joint_positions([0.3, 0.2]))
    assert P.shape == (2, 3)
    np.testing.assert_allclose(P[:, 0], 0)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(masses=[5, -3], lengths=[1, 1]), "masses"),
        (dict(masses=[5, 3], lengths=[1]), "lengths has 1 entries; expected 2"),
        (dict(masses=[5, 3], lengths=[1, 1], com=[1, np.nan]), "finite"),
        (dict(masses=[5, 3], lengths=[1, 0], com=[1, 0], inertias=[0, 0]), "singular"),
        (dict(masses=[], lengths=[]), "at least 1"),
    ],
)
def test_bad_parameters_raise_input_error(kwargs, fragment):
    with pytest.raises(InputError, match=fragment):
        dynamics.planar_arm(**kwargs)


def test_table2_case2_with_inertia_stays_regular():
    """ERRATA 1, note 9: with l2 -> 0 point masses make M singular, inertias keep it regular."""
    arm = dynamics.planar_arm(masses=[5, 3], lengths=[1, 0.5], com=[1, 0.5], inertias=[2, 5])
    assert np.linalg.eigvalsh(np.asarray(arm.M([0, 1.0]))).min() > 0
