"""Tests of rcopt.controller: computed torque on the nominal model (ERRATA 2) and saturation.

Oracle: with a perfect model and no disturbance, the closed loop is exactly
e'' + Kd e' + Kp e = M^-1 u_l per joint (e = q_r - q); saturation bounds hold.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rcopt.controller import compose_torque, computed_torque_function, saturate
from rcopt.dynamics import planar_arm
from rcopt.errors import InputError
from rcopt.friction import JointFriction


@pytest.fixture(scope="module")
def arm():
    return planar_arm(
        [5.0, 3.0], [1.0, 1.0], [1.0, 1.0], [2.0, 5.0],
        friction=[JointFriction(coulomb_torque=0.2, viscous_coefficient=0.1)] * 2,
    )


def test_closed_loop_error_dynamics_with_perfect_model(arm):
    ct = computed_torque_function(arm)
    assert ct.name() == "computed_torque"
    assert ct.name_in() == ["q", "dq", "q_r", "dq_r", "ddq_r", "Kp", "Kd"]
    rng = np.random.default_rng(0)
    Kp, Kd = np.array([100.0, 60.0]), np.array([20.0, 15.0])
    for _ in range(20):
        q, dq, q_r, dq_r, ddq_r, u_l = (rng.normal(size=2) for _ in range(6))
        u_b = np.asarray(ct(q, dq, q_r, dq_r, ddq_r, Kp, Kd)).ravel()
        tau = compose_torque(u_b, u_l, np.zeros(2))
        ddq = np.asarray(arm.forward_dynamics(q, dq, tau)).ravel()
        e, de, dde = q_r - q, dq_r - dq, ddq_r - ddq
        lhs = dde + Kd * de + Kp * e
        rhs = np.linalg.solve(np.asarray(arm.M(q)), u_l)
        # with e = q_r - q: e'' + Kd e' + Kp e = -M^-1 (u_l + tau_tilde)
        assert np.allclose(lhs, -rhs, atol=1e-10)


def test_compose_torque_subtracts_the_estimate():
    assert np.allclose(compose_torque(np.array([1.0, 2.0]), 0.5, np.array([0.25, 3.0])),
                       [1.25, -0.5])


def test_saturate_numpy_and_casadi():
    lim = [2.0, 1.0]
    assert np.allclose(saturate(np.array([3.0, -4.0]), lim), [2.0, -1.0])
    assert np.allclose(saturate(np.array([[0.5, 0.5], [-9, 9]]), lim), [[0.5, 0.5], [-2, 1]])
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [saturate(x, lim)])
    assert np.allclose(np.asarray(f([3.0, -0.5])).ravel(), [2.0, -0.5])
    assert saturate(x, None) is x
    with pytest.raises(InputError, match="torque_limit"):
        saturate(np.zeros(2), [1.0, -1.0])
    with pytest.raises(InputError, match="entries"):
        saturate(np.zeros(2), [1.0, 1.0, 1.0])


def test_docstring_examples_run():
    import doctest

    import rcopt.controller as module

    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 2 and result.failed == 0
