"""Tests of rcopt.friction: the Stribeck model of Table 3 in [1] and the smoothed Coulomb law."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rcopt.errors import InputError
from rcopt.friction import JointFriction, coulomb, friction_torque, stribeck

TABLE3_JOINT1 = dict(
    breakaway_torque=30e-3, breakaway_velocity=0.01, coulomb_torque=24e-3, viscous_coefficient=0.001
)


def _eval(expr_fun, v):
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [expr_fun(x)])
    return np.array([float(f(vi)) for vi in np.atleast_1d(v)])


def test_stribeck_peaks_at_breakaway():
    v = np.linspace(1e-4, 0.1, 20001)
    f = _eval(lambda x: stribeck(x, **TABLE3_JOINT1), v)
    k = int(np.argmax(f))
    assert v[k] == pytest.approx(0.01, rel=0.02)
    # Peak = T_brk + b * w_brk (up to tanh(10) of the Coulomb term).
    assert f[k] == pytest.approx(30e-3 + 0.001 * 0.01, rel=1e-3)


def test_stribeck_tends_to_coulomb_plus_viscous_and_is_odd():
    big = np.array([0.5, 1.0, 2.0])
    f = _eval(lambda x: stribeck(x, **TABLE3_JOINT1), big)
    np.testing.assert_allclose(f, 24e-3 + 0.001 * big, rtol=1e-9)
    v = np.linspace(-0.2, 0.2, 101)
    np.testing.assert_allclose(
        _eval(lambda x: stribeck(x, **TABLE3_JOINT1), v),
        -_eval(lambda x: stribeck(x, **TABLE3_JOINT1), -v),
        atol=1e-15,
    )
    assert _eval(lambda x: stribeck(x, **TABLE3_JOINT1), 0.0)[0] == 0.0


def test_coulomb_is_smoothed_sign():
    f = _eval(lambda x: coulomb(x, 0.5, 0.01), np.array([-1.0, -0.01, 0.0, 0.01, 1.0]))
    np.testing.assert_allclose(f, 0.5 * np.tanh(np.array([-100, -1, 0, 1, 100.0])), atol=1e-15)


def test_friction_torque_vector_mixes_models():
    joints = [
        JointFriction(**TABLE3_JOINT1),
        JointFriction(coulomb_torque=0.5, smoothing_velocity=0.01),
    ]
    dq = ca.SX.sym("dq", 2)
    f = ca.Function("f", [dq], [friction_torque(dq, joints)])
    out = np.asarray(f([1.0, 1.0])).ravel()
    np.testing.assert_allclose(out, [24e-3 + 0.001, 0.5 * np.tanh(100.0)], rtol=1e-9)


def test_bad_friction_parameters():
    with pytest.raises(InputError, match="breakaway_torque"):
        JointFriction(coulomb_torque=0.1, breakaway_torque=0.05)
    with pytest.raises(InputError, match="coulomb_torque"):
        JointFriction(coulomb_torque=-1.0)
    with pytest.raises(InputError, match="expected one JointFriction per joint"):
        friction_torque(ca.SX.sym("dq", 3), [JointFriction()])
