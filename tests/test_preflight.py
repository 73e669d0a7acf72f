"""rcopt.preflight: what `rcopt design` would refuse is known by `rcopt check`."""

from __future__ import annotations

import pytest

from rcopt.cli import main
from rcopt.errors import InputError
from rcopt.preflight import preflight, preflight_problems
from rcopt.problem import load_problem, problems_dir


def _painting(tmp_path, old: str, new: str):
    text = (problems_dir() / "painting.toml").read_text()
    assert old in text
    path = tmp_path / "painting.toml"
    path.write_text(text.replace(old, new))
    return path


def test_impossible_velocity_limit_is_refused_by_check(tmp_path, capsys):
    """A joint must move more between two fixed instants than its velocity limit allows."""
    path = _painting(tmp_path, "velocity_rad_s = [3.0, 3.0]", "velocity_rad_s = [0.5, 0.5]")
    spec = load_problem(path)
    problems = preflight_problems(spec)
    assert len(problems) == 1 and problems[0].is_error
    assert problems[0].commands == ("design",)
    msg = problems[0].message
    assert "[design.limits].velocity_rad_s = [0.5, 0.5]" in msg and str(path) in msg
    assert "expected a limit of at least" in msg
    with pytest.raises(InputError, match=r"velocity_rad_s = \[0\.5, 0\.5\]"):
        preflight(spec, "design")
    preflight(spec, "simulate")  # the quick reference has no limits to meet
    assert main(["check", "--task", str(path)]) == 2
    assert "velocity_rad_s = [0.5, 0.5]" in capsys.readouterr().err


def test_impossible_acceleration_limit_is_refused_by_check(tmp_path):
    path = _painting(tmp_path, "acceleration_rad_s2 = [20.0, 20.0]",
                     "acceleration_rad_s2 = [0.05, 0.05]")
    with pytest.raises(InputError, match=r"acceleration_rad_s2 = \[0\.05, 0\.05\].*from"):
        preflight(load_problem(path), "design")


def test_impossible_torque_limit_is_refused_by_check(tmp_path, capsys):
    """torque_Nm = [1, 1] cannot lift the painting arm from its home pose to the panel's top
    corner in the 1 s the path gives (a new-user trial: check passed, design failed)."""
    path = _painting(tmp_path, "torque_Nm = [400.0, 200.0]", "torque_Nm = [1.0, 1.0]")
    spec = load_problem(path)
    problems = preflight_problems(spec)
    assert len(problems) == 1 and problems[0].is_error and problems[0].commands == ("design",)
    msg = problems[0].message
    assert msg.startswith(f"{path}: [design.limits].torque_Nm = [1.0, 1.0]; from rest at t = 0 s")
    assert "allows at most 6 W" in msg and "expected torque limits at least" in msg
    preflight(spec, "simulate")
    assert main(["check", "--task", str(path)]) == 2
    assert "torque_Nm = [1.0, 1.0]" in capsys.readouterr().err


def test_torque_check_uses_the_designs_potential_energy():
    """The potential energy of the check is the one whose gradient is the gravity torque of the
    nominal inverse dynamics (the torque the design bounds), on both kinds of arm."""
    import casadi as ca
    import numpy as np

    from rcopt.arms import model_arm

    for name in ("painting.toml", "ur5_painting.toml"):
        arm = model_arm(load_problem(problems_dir() / name))
        n = arm.n_joints
        q = ca.SX.sym("q", n)
        dV = ca.Function("dV", [q], [ca.gradient(arm.energy(q, ca.DM.zeros(n))[1], q)])
        for qv in np.random.default_rng(1).uniform(-2, 2, (3, n)):
            g = np.asarray(arm.inverse_dynamics(qv, np.zeros(n), np.zeros(n))).ravel()
            assert np.allclose(np.asarray(dV(qv)).ravel(), g, rtol=1e-9, atol=1e-9)


def test_a_torque_limit_the_path_can_meet_passes(tmp_path):
    # 11 N m per joint allows 66 W against the 60 J rise in 1 s: not refused (necessary only)
    path = _painting(tmp_path, "torque_Nm = [400.0, 200.0]", "torque_Nm = [11.0, 11.0]")
    assert preflight_problems(load_problem(path)) == []
