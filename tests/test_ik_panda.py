"""Path IK on the shipped Panda (7 joints): a reachable pose from a start where IPOPT's pose NLP
stops at a local infeasibility is found through the closest configuration, and used."""

from __future__ import annotations

import numpy as np
import pytest

from rcopt.errors import InputError
from rcopt.ik import PoseIk, rotation_angle, rpy_matrix
from rcopt.problem import problems_dir
from rcopt.urdf import urdf_arm

# The approach pose of a user's Panda painting task (a new-user trial), and the Panda's "ready"
# configuration: from it IPOPT returns Infeasible_Problem_Detected, yet the pose is reachable
# with every joint at least 0.29 rad inside its limits.
P_APPROACH = [0.35, 0.0, 0.35]
RPY_APPROACH = [2.0707963267948966, 0.0, 1.5707963267948966]
Q_READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


@pytest.fixture(scope="module")
def panda():
    return urdf_arm(
        problems_dir() / "robots" / "panda.urdf", base_link="panda_link0", tip_link="panda_link8"
    )


def test_reachable_panda_pose_is_found_from_the_ready_pose(panda):
    R = rpy_matrix(RPY_APPROACH)
    ik = PoseIk(panda)
    res = ik.solve([P_APPROACH], [R], Q_READY, labels=["approach"])
    q = res.q[0]
    p = np.asarray(panda.tip(q), dtype=float).ravel()
    assert np.linalg.norm(p - P_APPROACH) < 1e-9
    assert rotation_angle(np.asarray(panda.tip_rotation(q), dtype=float), R) < 1e-9
    assert np.all(q >= ik.lower) and np.all(q <= ik.upper)
    # The result's own errors are the ones measured, and the first solve did fail (so this
    # covers the fallback, not the main solve).
    assert res.position_error_m[0] < 1e-9 and res.orientation_error_rad[0] < 1e-9
    assert res.status[0] != "Solve_Succeeded" and len(res.status) == 2


def test_closest_reaches_a_reachable_pose(panda):
    R = rpy_matrix(RPY_APPROACH)
    _, dist, ang = PoseIk(panda).closest(P_APPROACH, R, Q_READY)
    assert dist < 1e-12 and ang < 1e-12


def test_unreachable_panda_pose_is_refused_with_its_distance(panda):
    R = rpy_matrix(RPY_APPROACH)
    far = [1.5, 0.0, 0.35]  # beyond the Panda's reach (about 0.85 m from the shoulder)
    with pytest.raises(InputError) as info:
        PoseIk(panda).solve([far], [R], Q_READY, labels=["far"])
    msg = str(info.value)
    assert msg.startswith("far: not reachable")
    dist = float(msg.split("closest pose is ")[1].split(" m")[0])
    assert dist > 0.1
    assert msg.endswith("workspace, within 1e-09 m and 1e-09 rad.")
