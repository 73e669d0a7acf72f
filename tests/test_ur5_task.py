"""The UR5 task: URDF arms in problem files, their model and plant, and the 3-D path's IK.

Oracles: the plant's mass scale and payload against the same arm written into an edited URDF
(an independent route through the parser's fixed-link merging); the inverse kinematics against
forward kinematics (round trip to 1e-9 m / 1e-9 rad) and against the joint path that generated
the poses (branch kept); refusals checked by their messages.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("urdf_parser_py")

from rcopt.arms import model_arm, plant_arm  # noqa: E402
from rcopt.cli import main  # noqa: E402
from rcopt.dynamics import arm_from_parameters  # noqa: E402
from rcopt.errors import InputError, ProblemFileError  # noqa: E402
from rcopt.ik import PoseIk, path_ik, rotation_angle, rpy_matrix  # noqa: E402
from rcopt.problem import load_problem, problems_dir  # noqa: E402
from rcopt.urdf import urdf_arm  # noqa: E402

PROBLEMS = problems_dir()
UR5_TASK = PROBLEMS / "ur5_painting.toml"
UR5_URDF = PROBLEMS / "robots" / "ur5.urdf"


@pytest.fixture(scope="module")
def spec():
    return load_problem(UR5_TASK)


@pytest.fixture(scope="module")
def arm(spec):
    return model_arm(spec)


def _variant(tmp_path: Path, old: str, new: str, src: Path = UR5_TASK) -> Path:
    text = src.read_text()
    assert old in text, old
    out = tmp_path / src.name
    out.write_text(text.replace(old, new, 1))
    robots = tmp_path / "robots"
    if not robots.exists():
        robots.mkdir()
        (robots / "ur5.urdf").write_text(UR5_URDF.read_text())
    return out


# ------------------------------------------------------------------------------------------
# Problem files
# ------------------------------------------------------------------------------------------


def test_ur5_painting_loads_with_the_urdf_arm(spec):
    r = spec.robot
    assert r.is_urdf and r.n_joints == 6 and spec.n_joints == 6
    assert r.urdf_path == UR5_URDF and r.tip_link == "tool0"
    assert r.gravity == (0.0, 0.0, -9.81)
    assert r.joint_limits.names[0] == "shoulder_pan_joint"
    assert spec.plant.mass_scale == (1.1,) * 6 and spec.plant.payload_kg == 0.2
    assert spec.controller.Kp == (900.0,) * 6 and spec.ilc.q_filter_cutoff_hz is None
    assert np.asarray(spec.path.waypoints).shape == (13, 3)
    assert len(spec.path.orientation_rpy_rad) == 3


def test_check_ur5_painting(capsys):
    # valid for every command: verify certifies a URDF arm over its joint box
    # (rcopt.certificate.certify_urdf), design runs it and reports the stage it cannot certify
    assert main(["check", "--task", "ur5_painting"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].endswith("ur5_painting.toml: valid")
    assert not [line for line in out.splitlines() if line.startswith("refused by")]
    assert "6 joints from robots/ur5.urdf" in out
    assert "link masses x [1.1" in out and "payload 0.2 kg" in out


def test_gravity_defaults_to_minus_z_for_a_urdf_arm(tmp_path):
    path = _variant(tmp_path, "gravity = [0.0, 0.0, -9.81]   # m/s^2, base frame\n", "")
    assert load_problem(path).robot.gravity == (0.0, 0.0, -9.81)


@pytest.mark.parametrize(
    "old, new, fragments",
    [
        # a planar key with a URDF arm
        (
            'tip_link = "tool0"',
            'tip_link = "tool0"\nmasses = [1.0, 1.0]',
            ["[robot].masses", "urdf"],
        ),
        ("mass_scale = 1.1", "masses = [1.0, 1.0]", ["[plant].masses", "mass_scale"]),
        ("ik_start_rad", 'elbow = "up"\nik_start_rad', ["[path].elbow", "'up'"]),
        # the URDF file
        ('urdf = "robots/ur5.urdf"', 'urdf = "robots/ur6.urdf"', ["[robot].urdf", "ur6.urdf"]),
        ('tip_link = "tool0"', 'tip_link = "tool9"', ["[robot].tip_link", "tool9", "'tool0'"]),
        # the gravity vector
        ("gravity = [0.0, 0.0, -9.81]", "gravity = 9.81", ["[robot].gravity", "[gx, gy, gz]"]),
        # 3-D waypoints and orientations
        ("[0.40, 0.0, 0.10], [0.50", "[0.40, 0.0], [0.50", ["[path].waypoints", "[x, y, z]"]),
        (
            "orientation_rpy_rad = [\n",
            "orientation_rpy_rad = [[0.0, 0.0], \n",
            ["[path].orientation_rpy_rad", "[roll, pitch, yaw]"],
        ),
        ("mass_scale = 1.1", "mass_scale = -1.1", ["[plant].mass_scale", "-1.1", "positive"]),
        ("payload_kg = 0.2", "payload_kg = -0.2", ["[plant].payload_kg", "-0.2", ">= 0"]),
        (
            "payload_offset_m = [0.0, 0.0, 0.03]",
            "payload_offset_m = [0.0, 0.03]",
            ["[plant].payload_offset_m", "3 numbers"],
        ),
        ("Kp = 900.0", "Kp = [900.0, 900.0]", ["[controller].Kp", "6 positive numbers"]),
    ],
)
def test_bad_urdf_files_name_file_key_value(tmp_path, old, new, fragments):
    path = _variant(tmp_path, old, new)
    with pytest.raises(ProblemFileError) as err:
        load_problem(path)
    msg = str(err.value)
    assert str(path) in msg and "expected" in msg
    for frag in fragments:
        assert frag in msg, (frag, msg)


def test_orientation_is_required_for_a_urdf_path(tmp_path):
    text = UR5_TASK.read_text()
    start = text.index("orientation_rpy_rad = [")
    end = text.index("]\n", text.index("# retract", start)) + 2
    path = tmp_path / "ur5.toml"
    path.write_text(text[:start] + text[end:])
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "ur5.urdf").write_text(UR5_URDF.read_text())
    with pytest.raises(ProblemFileError, match=r"\[path\]\.orientation_rpy_rad is missing"):
        load_problem(path)


def test_urdf_keys_are_refused_for_a_planar_arm(tmp_path):
    src = PROBLEMS / "painting.toml"
    for old, new, key in (
        ("[plant]\n", "[plant]\npayload_kg = 1.0\n", "[plant].payload_kg"),
        ('elbow = "up"', 'elbow = "up"\nik_step_m = 0.01', "[path].ik_step_m"),
        ("gravity = 9.81", 'gravity = 9.81\ntip_link = "tool0"', "[robot].tip_link"),
    ):
        path = _variant(tmp_path, old, new, src=src)
        with pytest.raises(ProblemFileError, match=re.escape(key)) as err:
            load_problem(path)
        assert "planar arm" in str(err.value)
    path = _variant(tmp_path, "gravity = 9.81", "gravity = [0.0, -9.81]", src=src)
    with pytest.raises(ProblemFileError, match=r"\[robot\]\.gravity.*planar arm"):
        load_problem(path)


# ------------------------------------------------------------------------------------------
# The model and the plant
# ------------------------------------------------------------------------------------------


def test_model_and_plant_of_a_planar_problem_are_its_parameters():
    spec = load_problem(PROBLEMS / "painting.toml")
    q = np.array([0.3, -0.7])
    for got, params in (
        (model_arm(spec), spec.robot.parameters()),
        (plant_arm(spec), spec.plant.parameters(spec.robot)),
    ):
        want = arm_from_parameters(params)
        np.testing.assert_array_equal(np.asarray(got.M(q)), np.asarray(want.M(q)))
        np.testing.assert_array_equal(np.asarray(got.g(q)), np.asarray(want.g(q)))


def _edited_urdf(tmp_path: Path, scale: float, payload: float, offset: tuple) -> Path:
    """ur5.urdf with every link's mass and inertia scaled and a payload link on tool0."""
    tree = ET.parse(UR5_URDF)
    root = tree.getroot()
    for inertial in root.iter("inertial"):
        mass = inertial.find("mass")
        mass.set("value", repr(scale * float(mass.get("value"))))
        inertia = inertial.find("inertia")
        for k, v in inertia.attrib.items():
            inertia.set(k, repr(scale * float(v)))
    link = ET.SubElement(root, "link", name="payload")
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "mass", value=repr(payload))
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    zeros = dict.fromkeys(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"), "0")
    ET.SubElement(inertial, "inertia", **zeros)
    joint = ET.SubElement(root, "joint", name="payload_joint", type="fixed")
    ET.SubElement(joint, "parent", link="tool0")
    ET.SubElement(joint, "child", link="payload")
    ET.SubElement(joint, "origin", xyz=" ".join(repr(x) for x in offset), rpy="0 0 0")
    out = tmp_path / "ur5_heavy.urdf"
    tree.write(out)
    return out


def test_plant_mass_scale_and_payload_equal_an_edited_urdf(spec, tmp_path):
    plant = plant_arm(spec)
    edited = urdf_arm(
        _edited_urdf(tmp_path, 1.1, 0.2, (0.0, 0.0, 0.03)),
        "base_link",
        "tool0",
        spec.robot.gravity,
        friction=spec.plant.friction.joints(),
    )
    model = model_arm(spec)
    rng = np.random.default_rng(15)
    for _ in range(5):
        q, dq, ddq = rng.uniform(-np.pi, np.pi, (3, 6))
        M_p, M_e = np.asarray(plant.M(q)), np.asarray(edited.M(q))
        np.testing.assert_allclose(M_p, M_e, rtol=1e-12, atol=1e-12 * np.abs(M_e).max())
        np.testing.assert_allclose(
            np.asarray(plant.inverse_dynamics(q, dq, ddq)),
            np.asarray(edited.inverse_dynamics(q, dq, ddq)),
            rtol=1e-11,
            atol=1e-11,
        )
        # and the mismatch is real: the plant is heavier than the model
        assert np.linalg.eigvalsh(M_p - np.asarray(model.M(q))).min() > 0


def test_payload_offset_is_in_the_tool_frame(tmp_path):
    off = (0.05, -0.02, 0.1)
    a = urdf_arm(UR5_URDF, payload_mass=2.0, payload_offset=off)
    b = urdf_arm(_edited_urdf(tmp_path, 1.0, 2.0, off))
    q = np.array([0.4, -1.1, 1.3, -0.6, 0.9, 0.7])
    np.testing.assert_allclose(np.asarray(a.g(q)), np.asarray(b.g(q)), rtol=1e-12, atol=1e-12)
    with pytest.raises(InputError, match="payload_mass"):
        urdf_arm(UR5_URDF, payload_mass=-1.0)


# ------------------------------------------------------------------------------------------
# Inverse kinematics
# ------------------------------------------------------------------------------------------


def _poses(arm, qs):
    P = np.array([np.asarray(arm.tip(q), dtype=float).ravel() for q in qs])
    R = np.array([np.asarray(arm.tip_rotation(q), dtype=float) for q in qs])
    return P, R


def test_rpy_matrix_and_rotation_angle():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(1)
    for rpy in rng.uniform(-3, 3, (5, 3)):
        np.testing.assert_allclose(
            rpy_matrix(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-14
        )
        R = rpy_matrix(rpy)
        for angle in (1e-9, 0.3, 2.5):
            turn = Rotation.from_rotvec(angle * np.array([0.6, 0.0, 0.8])).as_matrix()
            assert rotation_angle(R @ turn, R) == pytest.approx(angle, rel=1e-6)


def test_ik_round_trip_to_1e9(arm):
    """FK of the IK equals the pose asked, to 1e-9 m and 1e-9 rad, from a start 0.2 rad off."""
    rng = np.random.default_rng(7)
    q_true = np.array([0.3, -1.2, 1.5, -1.0, 1.2, 0.4]) + rng.uniform(-0.3, 0.3, (8, 6))
    P, R = _poses(arm, q_true)
    ik = PoseIk(arm)
    for k in range(len(P)):
        res = ik.solve(P[k : k + 1], R[k : k + 1], q_true[k] + 0.2)
        P_got, R_got = _poses(arm, res.q)
        assert np.linalg.norm(P_got[0] - P[k]) < 1e-9
        assert rotation_angle(R_got[0], R[k]) < 1e-9
        assert res.position_error_m[0] < 1e-9 and res.orientation_error_rad[0] < 1e-9
        np.testing.assert_allclose(res.q[0], q_true[k], atol=1e-7)  # the nearby branch


def test_ik_keeps_the_branch_along_a_path(arm):
    """Poses made from a smooth joint path in one branch give that joint path back, although
    the same poses have other solutions (the elbow flipped, checked here)."""
    s = np.linspace(0.0, 1.0, 40)[:, None]
    q0 = np.array([0.2, -1.3, 1.6, -0.9, 1.1, 0.3])
    q1 = np.array([1.4, -0.8, 1.0, -1.6, 0.6, -0.5])
    qs = q0 + s * (q1 - q0)
    P, R = _poses(arm, qs)
    res = PoseIk(arm).solve(P, R, q0)
    np.testing.assert_allclose(res.q, qs, atol=1e-7)
    assert np.all(res.q[:, 2] > 0)  # elbow kept
    # another branch exists for the same pose: the elbow flipped, found from a start there
    elbow_down = np.array([0.2, -0.3, -1.6, 0.9, 1.1, 0.3])
    other = PoseIk(arm).solve(P[:1], R[:1], elbow_down)
    P_other, R_other = _poses(arm, other.q)
    assert np.linalg.norm(P_other[0] - P[0]) < 1e-9 and rotation_angle(R_other[0], R[0]) < 1e-9
    assert other.q[0, 2] < 0 and np.abs(other.q[0] - q0).max() > 1.0


def test_ik_refuses_an_unreachable_pose(arm):
    P, R = _poses(arm, [np.array([0.3, -1.2, 1.5, -1.0, 1.2, 0.4])])
    with pytest.raises(InputError, match=r"^far point: not reachable.*m and .* rad away"):
        PoseIk(arm).solve(3.0 * P, R, np.zeros(6), labels=["far point"])


def test_ik_refuses_a_singular_pose(arm):
    q = np.array([0.3, -1.2, 1.5, -1.0, 0.0, 0.4])  # wrist singular: q5 = 0
    P, R = _poses(arm, [q])
    with pytest.raises(InputError, match=r"^wrist: the arm is singular there"):
        PoseIk(arm).solve(P, R, q + 0.1, labels=["wrist"], min_singular_value=0.01)


def test_ik_refuses_a_path_through_a_singularity(arm):
    s = np.linspace(0.0, 1.0, 21)[:, None]
    q0 = np.array([0.3, -1.2, 1.5, -1.0, 0.6, 0.4])
    q1 = np.array([0.3, -1.2, 1.5, -1.0, -0.6, 0.4])  # the wrist passes q5 = 0
    P, R = _poses(arm, q0 + s * (q1 - q0))
    labels = [f"point {k}" for k in range(len(P))]
    with pytest.raises(InputError, match=r"^point 1[01]: the arm is singular"):
        PoseIk(arm).solve(P, R, q0, labels=labels, min_singular_value=0.01)


def test_ur5_painting_path_ik(spec, arm):
    """The shipped task: every waypoint met to 1e-9 with its part's orientation, away from
    singularities, in one branch."""
    solved = path_ik(spec, arm)
    w = solved.waypoint >= 0
    P, R = _poses(arm, solved.q)
    np.testing.assert_allclose(P, solved.positions, atol=1e-9)
    assert max(rotation_angle(a, b) for a, b in zip(R, solved.rotations, strict=True)) < 1e-9
    np.testing.assert_allclose(
        solved.positions[w], np.asarray(spec.path.waypoints)[solved.waypoint[w]], atol=1e-15
    )
    process = rpy_matrix(spec.path.orientation_rpy_rad[1])
    np.testing.assert_allclose(process[:, 2], [1.0, 0.0, 0.0], atol=1e-12)  # normal to the panel
    for k in range(spec.path.parts[0], spec.path.parts[1] + 1):
        j = np.flatnonzero(solved.waypoint == k)[0]
        assert rotation_angle(R[j], process) < 1e-9
    assert solved.ik.min_singular_value.min() > spec.path.min_singular_value
    assert np.abs(np.diff(solved.q, axis=0)).max() < 0.2  # steps of <= 2 cm: no jump
    assert solved.waypoint_q.shape == (13, 6)


def test_check_refuses_an_unreachable_waypoint_with_exit_2(tmp_path, capsys):
    path = _variant(
        tmp_path, "[0.55, 0.0, 0.55], [0.55, 0.25, 0.55]", "[1.55, 0.0, 0.55], [0.55, 0.25, 0.55]"
    )
    assert main(["check", "--task", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(path) in err and "waypoint 2 to 3" in err and "not reachable" in err


def test_check_refuses_a_singular_waypoint_with_exit_2(tmp_path, capsys):
    path = _variant(tmp_path, "ik_start_rad =", "min_singular_value = 0.5\nik_start_rad =")
    assert main(["check", "--task", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "waypoint 0" in err and "singular" in err and "min_singular_value = 0.5" in err


# ------------------------------------------------------------------------------------------
# The trial and the rollout of the 6-joint arm
# ------------------------------------------------------------------------------------------


def test_trial_setup_of_ur5_painting(spec):
    from rcopt.trial import trial_setup

    setup = trial_setup(spec)
    n = 6
    assert setup.n_joints == n and setup.layout.n == n and setup.layout.moving_base
    assert setup.stages.shape == (6000, 3 * (4 * n + 5))
    assert setup.M_ref.shape == (6001, n, n)
    # the scaling table is the model's inertia on the reference, symmetric positive definite
    q0 = setup.x0[:n]
    np.testing.assert_allclose(setup.M_ref[0], np.asarray(model_arm(spec).M(q0)), rtol=1e-14)
    assert np.linalg.eigvalsh(setup.M_ref[::500]).min() > 0
    # the reference starts at the IK of waypoint 0, at rest
    np.testing.assert_allclose(q0, path_ik(spec, model_arm(spec)).q[0], atol=1e-12)
    np.testing.assert_array_equal(setup.x0[n : 2 * n], 0.0)


@pytest.mark.slow
def test_nominal_ur5_rollout_tracks_exactly(spec):
    """Plant = model, no disturbance, no base motion, observer off: the compiled 6-joint rollout
    tracks the IK reference to the integration error (an invariant of computed torque)."""
    import dataclasses

    from rcopt.problem import BaseSpec, PlantSpec
    from rcopt.simulation import simulate

    nominal = dataclasses.replace(
        spec,
        plant=PlantSpec(),
        base=BaseSpec(),
        observer=dataclasses.replace(spec.observer, enabled=False),
    )
    res = simulate(nominal, iterations=1, progress=False, backend="compiled")
    assert res.rms_rad.max() < 1e-8


@pytest.mark.slow
def test_simulate_ur5_painting_learns(spec):
    """rcopt simulate --task ur5_painting: 80 trials of the compiled 6-joint rollout; the
    learning law brings the RMS error down by more than 5 times."""
    from rcopt.simulation import simulate

    res = simulate(spec, progress=False, backend="compiled")
    rms = res.rms_rad
    assert rms.shape == (80,)
    assert rms[-1] < 0.2 * rms[0]


# ------------------------------------------------------------------------------------------
# The C package of the 6-joint arm
# ------------------------------------------------------------------------------------------


def test_controller_functions_of_ur5_painting(spec):
    """The deployed loop's Functions are built from the URDF model and plant (6 joints); where
    the observer estimate is zero the generated step is computed torque on the model,
    M(q) (ddq_r + Kd (dq_r - dq) + Kp (q_r - q)) + C(q, dq) dq + g(q)."""
    from rcopt.sampled_loop import controller_functions, plant_function

    fns = controller_functions(spec)
    step = fns["step"]
    assert step.size1_in(0) == 6 and step.size1_out(0) == 6
    assert plant_function(spec).size1_in(1) == 12  # x = (q, dq) of the 6-joint plant
    model = model_arm(spec)
    rng = np.random.default_rng(17)
    for _ in range(3):
        q, dq, q_r, dq_r, ddq_r = rng.uniform(-1.0, 1.0, (5, 6))
        z = fns["observer_init"](q, dq)  # tau_hat = 0 at (q, dq)
        tau, _ = step(q, dq, z, q_r, dq_r, ddq_r, np.zeros(6))
        a = ddq_r + np.asarray(spec.controller.Kd) * (dq_r - dq) + np.asarray(
            spec.controller.Kp) * (q_r - q)
        M = np.asarray(model.M(q))
        want = M @ a + np.asarray(model.C(q, dq)) @ dq + np.asarray(model.g(q)).ravel()
        np.testing.assert_allclose(np.asarray(tau).ravel(), want, rtol=1e-10,
                                   atol=1e-10 * np.abs(want).max())


@pytest.mark.slow  # 30-40 s: two 6-joint trials simulated, two sampled, gcc twice
def test_codegen_ur5_painting_builds_and_agrees_with_python(tmp_path, capsys, monkeypatch):
    """rcopt codegen --task ur5_painting --iterations 2: the 6-joint package builds with the
    strict flags, its example runs, and the C trials agree with the Python sampled-data loop
    (and --continuous with rcopt simulate) to 1e-9 relative."""
    import rcopt.codegen as cg
    from rcopt._native import find_compiler

    if find_compiler() is None:
        pytest.skip("no C compiler (gcc, cc, $CC)")
    written = []

    def spy(*args, **kwargs):  # the package the command writes, to compare with its loop
        written.append(cg_write(*args, **kwargs))
        return written[-1]

    cg_write = cg.write_package
    monkeypatch.setattr(cg, "write_package", spy)
    out = tmp_path / "ur5"
    argv = ["codegen", "--task", "ur5_painting", "--iterations", "2", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    rel = re.search(r"agrees with the Python loop to (\S+), --continuous with rcopt simulate to "
                    r"(\S+) relative", printed)
    assert rel is not None, printed
    assert float(rel.group(1)) <= 1e-9 and float(rel.group(2)) <= 1e-9
    (res,) = written
    assert res.trial == 2 and res.loop.n_joints == 6
    header = (out / "rcopt_controller.h").read_text()
    assert "#define RCOPT_N_JOINTS 6" in header and "#define RCOPT_TRIAL 2" in header
    # built again here, independently of the command, with the strict flags
    assert {"-std=c99", "-Wall", "-Wextra", "-Werror"} <= set(cg.CODEGEN_CFLAGS)
    exe = cg.build_example(out, tmp_path / "build")
    rms_c = cg.run_example(exe, 2)  # trials 2 and 3: learning on the target in between
    rms_py = [t.rms_rad for t in res.loop.run_trials(res.v, 2)]
    np.testing.assert_allclose(rms_c, rms_py, rtol=1e-9)
    assert rms_c[0] == pytest.approx(res.rms_sampled_rad, rel=1e-9)
    assert rms_c[1] < rms_c[0]  # the learning on the target goes on
    rms_cont = cg.run_example(exe, continuous=True)[0]
    assert rms_cont == pytest.approx(res.rms_continuous_rad, rel=1e-9)


# ------------------------------------------------------------------------------------------
# rcopt design --task ur5_painting: the whole chain, and the report's n-joint figures
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_design(spec):
    """The design of ur5_painting with one method and two trials, no C code, the nominal
    model's certificate over the task's joint box (rho = 1: no branch and bound; about 8 s),
    and the stage lines it printed."""
    from rcopt.pipeline import design

    events = []
    res = design(spec, methods=["cubic"], iterations=2, codegen=False, scope="nominal",
                 progress=events.append)
    return res, [e.line() for e in events if e.state == "done"]


def test_design_of_ur5_painting_runs_every_stage(small_design):
    """The pipeline takes the 6-joint URDF arm: the reference is the design NLP's (the stage
    line gives IPOPT's status), the trials run, and the stability stage gives the scoped
    verdict of certify_urdf over the task's joint box, with the check that the reference and
    the trials stay in that box."""
    from rcopt.box_certificate import BoxCertificate

    res, lines = small_design
    m = res.methods["cubic"]
    (ref_line,) = [line for line in lines if line.startswith("[reference cubic]")]
    assert m.reference_note == "" and m.reference.solver.success
    assert m.reference.solver.status in ref_line
    assert m.simulation.n_trials == 2 and m.simulation.rms_joint_rad.shape == (2, 6)
    assert m.simulation.rms_rad[1] < m.simulation.rms_rad[0]
    (stab_line,) = [line for line in lines if line.startswith("[stability]")]
    s = res.stability
    assert isinstance(s, BoxCertificate) and s.certified and res.certified
    assert stab_line.endswith(s.verdict_line())
    assert s.verdict_line().startswith("CERTIFIED for the nominal model")
    assert "over the task's joint box" in s.scope and s.rho.box.describe() in s.scope
    coverage = dict(s.coverage)
    assert coverage["task's joint box"].startswith("the references of cubic and their first")
    assert coverage["ISS-gain LMIs"] == "not covered for URDF arms"
    ok, text = res.verdict_lines()[1]
    assert ok and text.startswith(f"Stability: {s.verdict_line()}: ")
    assert "decay alpha = " in text and "ILC monotone" in text


def test_a_trial_leaving_the_task_box_is_not_certified(small_design):
    """_stay_in_box: where a reference or a trial leaves the task's joint box, the design is
    not certified and the reason names the method, the signal, the time and the box."""
    import dataclasses

    from rcopt.pipeline import _stay_in_box

    res, _ = small_design
    s = res.stability
    m = res.methods["cubic"]
    box = s.rho.box
    k = box.active.index(4)  # wrist_2_joint: moves by 1.1 rad along the path
    q_r = np.asarray(m.simulation.first.q_r)[:, 4]
    tight = dataclasses.replace(box, domain_hi=tuple(
        float(np.median(q_r)) if i == k else v for i, v in enumerate(box.domain_hi)))
    assert box.contains(m.simulation.first.q).all()
    assert not box.contains(m.simulation.first.q + np.eye(6)[4] * 10).any()
    cert = dataclasses.replace(s, rho=dataclasses.replace(s.rho, box=tight),
                               coverage=s.coverage[:-1])
    out = _stay_in_box(cert, res.methods)
    assert not out.certified
    (reason,) = out.reasons
    assert reason.startswith(f"cubic's reference leaves {tight.label} at t = ")
    assert tight.describe() in reason
    assert _stay_in_box(None, res.methods) is None


def test_task_joint_box_is_the_path_ik_range_with_its_margin(spec):
    """task_joint_box: the range of path_ik of the path widened by the margin on each side,
    cut to the URDF's limits; shoulder_pan_joint, which M does not see, is left out."""
    from rcopt.box_certificate import TASK_BOX_MARGIN_RAD, task_joint_box

    box = task_joint_box(spec)
    Q = path_ik(spec, model_arm(spec)).q
    assert box.active == (1, 2, 3, 4, 5)
    for k, j in enumerate(box.active):
        assert box.domain_lo[k] == pytest.approx(max(Q[:, j].min() - TASK_BOX_MARGIN_RAD,
                                                     box.lower[j]), abs=1e-12)
        assert box.domain_hi[k] == pytest.approx(min(Q[:, j].max() + TASK_BOX_MARGIN_RAD,
                                                     box.upper[j]), abs=1e-12)
    assert box.contains(Q).all() and "0.1 rad wider" in box.label
    wide = task_joint_box(spec, margin_rad=0.3)
    assert all(w <= b for w, b in zip(wide.domain_lo, box.domain_lo, strict=True))


def test_metrics_of_ur5_painting_follow_the_schema(small_design):
    """metrics.json of the URDF design validates against docs/metrics.schema.json, with the
    joint-box certificate (certificate.json's content) as its stability section."""
    import json

    import jsonschema

    from rcopt.report import metrics_dict

    res, _ = small_design
    schema = json.loads((Path(__file__).parents[1] / "docs" / "metrics.schema.json").read_text())
    metrics = json.loads(json.dumps(metrics_dict(res, report_s=0.0)))
    jsonschema.validate(metrics, schema)
    assert metrics["task"]["n_joints"] == 6
    stab = metrics["stability"]
    assert stab["rcopt_certificate"] == "urdf-box-1" and stab["certified"] is True
    assert stab["certificate"] == "stability/certificate.json"
    assert stab["parameters"]["joint_box"]["active"] == [1, 2, 3, 4, 5]
    assert "not_solved_because" not in metrics["methods"]["cubic"]["design"]


def test_stability_section_of_a_urdf_report(small_design, tmp_path):
    """The report of a URDF arm: the stability table has the joint box's rows, the scope
    sentence and links, and stability/ has the files rcopt verify writes."""
    from rcopt.report import write_report

    res, _ = small_design
    folder = write_report(res, tmp_path / "r", figures=())
    text = (folder / "report.md").read_text()
    section = text.split("## Stability", 1)[1].split("## Timings", 1)[0]
    assert "| rho = eig(M_p^-1 M_n) over the task's joint box | yes | [1, 1]" in section
    assert "| decay rate (every mode) | yes | alpha = " in section
    assert "| ILC, every mode | yes |" in section and "| ISS gain | no |" in section
    assert f"Scope: {res.stability.verdict_line()}." in section
    assert sorted(p.name for p in (folder / "stability").iterdir()) == [
        "certificate.json", "stability.md"]


def test_design_exits_2_on_an_infeasible_limit(tmp_path, capsys):
    """A velocity limit the path's fixed instants rule out is an input error of the design
    NLP: rcopt design exits 2 naming the file, the key, its value and what is needed, and
    does not fall back to inverse kinematics at the knots."""
    path = _variant(tmp_path, "velocity_rad_s = 3.14", "velocity_rad_s = 0.3")
    out = tmp_path / "out"
    assert main(["design", "--task", str(path), "--methods", "cubic", "--iterations", "1",
                 "--no-codegen", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0], err
    assert "[design.limits].velocity_rad_s = [0.3, 0.3, 0.3, 0.3, 0.3, 0.3]" in err[0]
    assert "expected a limit of at least" in err[0]
    assert not out.exists() or not any(out.iterdir())


def test_design_exits_2_on_an_unreachable_waypoint(tmp_path, capsys):
    path = _variant(
        tmp_path, "[0.55, 0.0, 0.55], [0.55, 0.25, 0.55]", "[1.55, 0.0, 0.55], [0.55, 0.25, 0.55]"
    )
    assert main(["design", "--task", str(path), "--methods", "cubic", "--iterations", "1",
                 "--no-codegen", "--quiet", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err
    assert "waypoint 2 to 3" in err and "not reachable" in err


def _short_solver(spec, max_iter):
    import dataclasses

    d = spec.design
    return dataclasses.replace(spec, design=dataclasses.replace(
        d, solver=dataclasses.replace(d.solver, max_iter=max_iter)))


def test_reference_falls_back_only_on_a_numerical_stop(spec, monkeypatch):
    """_design_reference of a URDF arm: IPOPT stopped by its iteration limit (a numerical
    stop, URDF_FALLBACK_STATUSES) gives inverse kinematics at the knots with IPOPT's message
    as the note; a problem IPOPT proves infeasible and an input error are raised."""
    import rcopt.pipeline as pl
    from rcopt.errors import SolverError

    ref, note = pl._design_reference(_short_solver(spec, 2), "cubic", "nonuniform")
    assert "Maximum_Iterations_Exceeded" in note and ref.solver is None
    assert "Maximum_Iterations_Exceeded" in pl.URDF_FALLBACK_STATUSES
    for err in (SolverError("infeasible", status="Infeasible_Problem_Detected"),
                SolverError("interrupted", status="NonIpopt_Exception_Thrown"),
                InputError("[design.limits].torque_Nm = [1.0]; expected ...")):
        def refuse(*args, _err=err, **kwargs):
            if kwargs.get("solve", True):
                raise _err
            raise AssertionError("fell back")
        monkeypatch.setattr(pl, "design_reference", refuse)
        with pytest.raises(type(err), match=str(err).split(";")[0].replace("[", r"\[")):
            pl._design_reference(spec, "cubic", "nonuniform")


def _drawn(png: bytes) -> float:
    import io

    from matplotlib.image import imread

    rgb = imread(io.BytesIO(png), format="png")[..., :3]
    return float(np.mean(np.any(rgb < 0.95, axis=-1)))


def test_plane_of_the_process_waypoints_is_the_panel(spec):
    """The report draws the process part in the plane of its waypoints: for ur5_painting
    that is the vertical plane x = 0.55 m (the panel's stand-off plane), spanned by +y and
    +z."""
    from rcopt.report_figures import _direction, _plane_axes

    wp = np.asarray(spec.path.waypoints, dtype=float)
    a, b = spec.path.parts
    centre, u, v = _plane_axes(wp[a : b + 1])
    np.testing.assert_allclose(centre, [0.55, 0.0, 0.40], atol=1e-12)
    np.testing.assert_allclose(np.abs(np.cross(u, v)), [1.0, 0.0, 0.0], atol=1e-12)
    assert (_direction(u), _direction(v)) == ("y", "z")
    assert _direction(np.array([0.6, 0.8, 0.0])) == "along (0.60, 0.80, 0.00)"


def test_spatial_figures_of_ur5_painting(small_design, monkeypatch):
    """A URDF arm's report has the 3-D task-space figure (the arm through its joint frames
    from the model's forward kinematics) and per-joint RMS errors; the other figures keep
    their names. The arm is drawn from joint_positions at each pose (checked by a spy)."""
    import rcopt.report_figures as rf

    res, _ = small_design
    drawn = []
    arm = res.arm

    class Spy:
        def __getattr__(self, name):
            return getattr(arm, name)

        def joint_positions(self, q):
            P = np.asarray(arm.joint_positions(q), dtype=float)
            drawn.append(P)
            return P

    import dataclasses

    spied = dataclasses.replace(res, arm=Spy())
    for name in ("task_space.png", "rms.png"):
        plot, caption = rf._SPATIAL[name]
        png = plot(spied)
        assert png.startswith(b"\x89PNG") and _drawn(png) > 0.05, name
    assert len(drawn) == rf._N_POSES_3D
    for P in drawn:  # n joint origins and the tip, in 3-D
        assert P.shape == (3, 7)
    # a 6-joint arm's per-joint figures are laid out in two columns
    from rcopt.report_figures import _figure, _joint_axes

    fig = _figure(12.0, 8.0)
    axes = _joint_axes(fig, 6)
    assert len(axes) == 6 and len({round(a.get_position().x0, 3) for a in axes}) == 2
    fig2 = _figure(8.0, 6.0)
    assert len({round(a.get_position().x0, 3) for a in _joint_axes(fig2, 2)}) == 1


# ------------------------------------------------------------------------------------------
# benchmarks/ur5_rollout.py: the solve_ivp baseline solves the same closed loop
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ur5_bench():
    pytest.importorskip("pinocchio")
    import importlib.util
    import sys

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "ur5_rollout.py"
    name = "_rcopt_bench_ur5_rollout"
    if name not in sys.modules:
        mod_spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(mod_spec)
        sys.modules[name] = mod
        mod_spec.loader.exec_module(mod)
    bench = sys.modules[name]
    spec, _, setup = bench.load()
    return bench, spec, setup, bench.PinBaseline(spec, setup.t_half, setup.reference_half)


def test_ur5_baseline_right_hand_side_is_rcopts_closed_loop(ur5_bench):
    """The baseline's numpy right-hand side on numeric Pinocchio equals the closed loop built
    from rcopt's own functions (computed torque, observer A, the plant's moving-base forward
    dynamics, the disturbance and base motion of the file) at random states and times, to
    1e-9 relative: two independent codings of one ODE."""
    import casadi as ca

    from rcopt.controller import computed_torque_function
    from rcopt.scenario import base_motion_expr, disturbance_expr

    bench, spec, setup, base = ur5_bench
    n = 6
    feedback = computed_torque_function(setup.model)
    obs = setup.observer
    Kp, Kd, gain = (setup.params[k * n : (k + 1) * n] for k in range(3))
    rng = np.random.default_rng(23)
    u_l = rng.normal(0.0, 0.5, (setup.n_steps + 1, n))
    for _ in range(4):
        t = float(rng.uniform(0.0, setup.duration_s))
        x = np.concatenate([rng.uniform(-2.0, 2.0, n), rng.normal(0.0, 1.0, n),
                            rng.normal(0.0, 1.0, n)])
        q, dq, z = x[:n], x[n : 2 * n], x[2 * n :]
        q_r, dq_r, ddq_r = (p(t) for p in base.reference)
        k = int(np.floor(t / setup.sample_time_s + 1e-9))
        u_b = np.asarray(feedback(q, dq, q_r, dq_r, ddq_r, Kp, Kd)).ravel()
        tau_hat = np.asarray(obs.output(q, dq, z, gain)).ravel()
        tau = u_b + u_l[k] - tau_hat
        dz = np.asarray(obs.dynamics(q, dq, z, tau, gain)).ravel()
        tau_d = np.asarray(ca.evalf(disturbance_expr(spec, t))).ravel()
        b = np.asarray(ca.evalf(base_motion_expr(spec, t))).ravel()
        ddq = np.asarray(setup.plant.forward_dynamics_base(q, dq, tau + tau_d, b)).ravel()
        want = np.concatenate([dq, ddq, dz])
        got = base.rhs(t, x, u_l)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    # the baseline's reference is rcopt's, to round-off in q_r
    ts = rng.uniform(0.0, setup.duration_s, 20)
    from rcopt.trajectory import reference_for

    ref = reference_for(spec)
    for t in ts:
        np.testing.assert_allclose(base.reference[0](t), np.asarray(ref(t, 0)).ravel(),
                                   atol=1e-13)


def test_ur5_baseline_trajectory_agrees_with_the_rollout(ur5_bench):
    """Over the first 0.3 s of trial 1, the solve_ivp baseline (RK45, rtol 1e-10) and rcopt's
    rollout (RK4, h = 1 ms) give the same joint angles to 1e-6 rad (measured 3e-7 rad, RK4's
    own error; the tracking error there is 1e-2 rad) and the same tracking error's RMS to
    1e-4 relative, so the benchmark's ratio compares two solutions of one problem."""
    bench, spec, setup, base = ur5_bench
    rollout = bench.rcopt_rollout(setup, "auto")
    res = bench.run_rcopt(setup, rollout, 1)
    m = 301
    x_ref = res["x_last"][:m]
    x, nfev = base.trial(setup.x0, np.zeros((setup.n_steps + 1, 6)), setup.t[:m],
                         rtol=1e-10, atol=1e-12)
    assert nfev > 0
    assert np.max(np.abs(x[:, :6] - x_ref[:, :6])) < 1e-6
    assert np.max(np.abs(x[:, 6:12] - x_ref[:, 6:12])) < 1e-4
    e, e_ref = setup.q_r[:m] - x[:, :6], setup.q_r[:m] - x_ref[:, :6]
    assert np.max(np.abs(e_ref)) > 1e-3  # the loop does track with an error worth comparing
    rms, rms_ref = np.sqrt(np.mean(e * e)), np.sqrt(np.mean(e_ref * e_ref))
    assert abs(rms - rms_ref) < 1e-4 * rms_ref


def test_compare_placements_of_a_urdf_arm_without_the_design_nlp(spec):
    """rcopt design --compare-placements on the URDF arm: where the reference fell back to
    inverse kinematics at the knots (IPOPT stopped by a 2-iteration limit here) there is
    nothing to compare, the stage says so instead of failing on the "optimized" placement
    (which needs the NLP), and the verdict's reference line gives IPOPT's message."""
    from rcopt.pipeline import design

    events = []
    res = design(_short_solver(spec, 2), methods=["cubic"], iterations=1, codegen=False,
                 compare_placements=True, scope="nominal", progress=events.append)
    m = res.methods["cubic"]
    assert "Maximum_Iterations_Exceeded" in m.reference_note
    assert m.placements == {}
    skipped = [e for e in events if e.stage == "reference" and e.state == "skipped"]
    assert len(skipped) == 1 and "placements not compared" in skipped[0].message
    (ref_line,) = [t for ok, t in res.verdict_lines() if t.startswith("Reference: ")]
    assert "cubic interpolated from inverse kinematics" in ref_line
    assert not res.success


@pytest.mark.slow  # 83 s at load 3, 190 s at load 9-11 (docs/robots.md)
def test_rcopt_design_ur5_painting_converges_and_is_certified(tmp_path, capsys):
    """rcopt design --task ur5_painting: every method converges (last / first RMS below
    [ilc].converged_ratio), the plant is certified over the task's joint box, and the
    command exits 0."""
    import json

    out = tmp_path / "ur5"
    assert main(["design", "--task", "ur5_painting", "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    for m in metrics["methods"].values():
        assert m["verdict"] == "converged" and m["ratio_last_first"] < 0.1
    stab = metrics["stability"]
    assert stab["certified"] and stab["scope_key"] == "plant"
    assert "over the task's joint box" in stab["scope"]
    assert (out / "stability" / "certificate.json").exists()
