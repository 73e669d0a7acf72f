"""Tests of rcopt.trajectory: inverse kinematics, the timed path, knot placement, rest-to-rest
references and the reference-design NLP."""

from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np
import pytest
from helpers import SMALL
from helpers import painting_variant as _variant

from rcopt import dynamics, ik
from rcopt.errors import InputError, SolverError
from rcopt.problem import load_problem
from rcopt.splines import interpolate, trajectory_metrics
from rcopt.trajectory import (
    RestToRest,
    _waypoint_error,
    design_reference,
    dwell_windows,
    ik_two_link,
    knot_layout,
    knot_times,
    reference_for,
    sample_path,
    timed_path,
)

ROOT = Path(__file__).resolve().parents[1]
PAINTING = ROOT / "rcopt" / "problems" / "painting.toml"


@functools.lru_cache(maxsize=1)
def _small_painting(tmpdir: str) -> Path:
    return _variant(
        Path(tmpdir),
        SMALL,
        "small.toml",
    )


@pytest.mark.parametrize("elbow", ["down", "up"])
def test_ik_round_trip(elbow):
    rng = np.random.default_rng(1)
    l1, l2 = 1.0, 0.7
    r = rng.uniform(0.35, 1.65, 200)
    ang = rng.uniform(-np.pi, np.pi, 200)
    pts = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    q = ik_two_link(pts, l1, l2, elbow=elbow)
    arm = dynamics.planar_arm(masses=[1, 1], lengths=[l1, l2])
    tips = np.asarray(arm.tip.map(len(q))(q.T)).T
    np.testing.assert_allclose(tips, pts, atol=1e-12)
    assert np.all(q[:, 1] <= 1e-12) if elbow == "up" else np.all(q[:, 1] >= -1e-12)
    # "up": the elbow lies to the left of the line from the base to the tip (above it for a
    # tip in front of the base).
    elbow_xy = l1 * np.column_stack([np.cos(q[:, 0]), np.sin(q[:, 0])])
    side = np.sign(pts[:, 0] * elbow_xy[:, 1] - pts[:, 1] * elbow_xy[:, 0])
    assert np.all(side[np.abs(np.sin(q[:, 1])) > 1e-6] == (1 if elbow == "up" else -1))


def test_ik_unreachable_names_point_and_range():
    with pytest.raises(InputError, match=r"waypoint 1 = \(2.5, 0\) m .* r <= 2 m"):
        ik_two_link([[1.0, 0.0], [2.5, 0.0]], 1.0, 1.0)


def test_knot_times_per_part():
    t, part = knot_times([1.0, 4.0, 1.0], [3, 20, 3], "nonuniform")
    assert t.size == 27 and t[0] == 0 and t[-1] == pytest.approx(6.0)
    assert np.bincount(part).tolist() == [3, 20, 3]
    assert {1.0, 5.0} <= set(np.round(t, 12))
    np.testing.assert_allclose(np.diff(t[3:23]), 0.2)
    t, _ = knot_times([1.0, 4.0, 1.0], [3, 20, 3], "uniform")
    np.testing.assert_allclose(np.diff(t), 6.0 / 26)


def test_timed_path_meets_waypoints_durations_and_dwells(tmp_path):
    path = load_problem(ROOT / "rcopt" / "problems" / "welding.toml").path
    assert path is not None
    tb, pb, idx = timed_path(path)
    assert np.all(np.diff(tb) >= 0)
    assert tb[-1] == pytest.approx(sum(path.durations_s))
    bounds = np.cumsum(path.durations_s)
    a, b = path.parts
    # The process part starts at the end of the approach and ends at its own end.
    assert tb[np.flatnonzero(idx == a)[0]] == pytest.approx(bounds[0])
    assert tb[np.flatnonzero(idx == b)[-1]] == pytest.approx(bounds[1])
    # The tool rests during each dwell.
    for k, d in enumerate(path.dwell_s):
        if d > 0:
            t0, t1 = tb[idx == k][[0, -1]]
            assert t1 - t0 == pytest.approx(d)
            inside = np.linspace(t0, t1, 7)
            np.testing.assert_allclose(
                sample_path(path, inside), np.tile(path.waypoints[k], (7, 1))
            )
    # Constant speed between breakpoints within a part: speed is the same on all moves of the
    # approach part of painting.
    p = load_problem(PAINTING).path
    assert p is not None
    t = np.linspace(0.0, 1.0, 2001)
    v = np.linalg.norm(np.diff(sample_path(p, t), axis=0), axis=1) / np.diff(t)
    # (the one sample interval that straddles the corner cuts it and is shorter)
    assert np.mean(np.isclose(v, v[0], rtol=1e-9, atol=0)) > 0.995


def test_rest_to_rest_derivatives():
    ref = RestToRest(np.array([[0.0, 0.0], [1.0, -0.8], [0.0, 0.0]]), np.array([2.0, 2.0]))
    t = np.linspace(0, 4, 4001)
    for nu in range(3):
        f = ref(t, nu)
        d = ref(t, nu + 1)
        fd = np.gradient(f, t, axis=0)
        away = (np.abs(t - 2.0) > 2e-3) & (t > 2e-3) & (t < 4 - 2e-3)  # jerk jumps at knots
        np.testing.assert_allclose(fd[away], d[away], atol=2e-4 * max(1, abs(d).max()))
    for nu in (1, 2):
        np.testing.assert_allclose(ref([0.0, 2.0, 4.0], nu), 0.0, atol=1e-14)
    np.testing.assert_allclose(ref([2.0]), [[1.0, -0.8]])


def test_reference_for_joint_path_problem():
    spec = load_problem(ROOT / "benchmarks" / "ilc_reference.toml")
    ref = reference_for(spec)
    np.testing.assert_allclose(ref([1.0]), [[0.5, -0.4]], atol=1e-15)


def test_quick_reference_interpolates_timed_path():
    spec = load_problem(PAINTING)
    d = design_reference(spec, "improved", solve=False)
    arm = dynamics.planar_arm(masses=[5, 3], lengths=list(spec.robot.lengths))
    q = d.trajectory(d.knot_times)
    tips = np.asarray(arm.tip.map(len(q))(q.T)).T
    np.testing.assert_allclose(tips, sample_path(spec.path, d.knot_times), atol=1e-10)


@pytest.mark.parametrize("method", ["cubic", "improved", "quintic"])
def test_design_meets_waypoints_and_limits(tmp_path, method):
    spec = load_problem(_small_painting(str(tmp_path)))
    d = design_reference(spec, method, placement="nonuniform")
    assert d.solver is not None and d.solver.success, d.solver
    assert d.objective is not None
    assert d.objective.max_waypoint_error_m < 1e-8
    # Limits on a dense grid (the NLP enforces them on its sample points, knots included).
    t = np.linspace(0, d.duration_s, 6001)
    lim = spec.design.limits
    q, dq, ddq = (d.trajectory(t, nu) for nu in range(3))
    assert np.all(np.abs(dq) <= 1.02 * np.asarray(lim.velocity_rad_s))
    assert np.all(np.abs(ddq) <= 1.02 * np.asarray(lim.acceleration_rad_s2))
    nominal = dynamics.arm_from_parameters(spec.robot.parameters())
    tau = np.asarray(nominal.inverse_dynamics.map(t.size)(q.T, dq.T, ddq.T)).T
    assert np.all(np.abs(tau) <= 1.02 * np.asarray(lim.torque_Nm))
    # The design reports the same dense check (on the 1 ms grid).
    dense = max(
        np.max(np.abs(dq) / np.asarray(lim.velocity_rad_s)),
        np.max(np.abs(ddq) / np.asarray(lim.acceleration_rad_s2)),
        np.max(np.abs(tau) / np.asarray(lim.torque_Nm)),
    )
    assert d.objective.max_limit_ratio == pytest.approx(dense, rel=2e-3)
    # Rest at start and end.
    np.testing.assert_allclose(d.trajectory([0.0, d.duration_s], 1), 0.0, atol=1e-9)
    if method in ("improved", "quintic"):
        np.testing.assert_allclose(d.trajectory([0.0, d.duration_s], 2), 0.0, atol=1e-7)
    # The exact jerk integral of the NLP agrees with the spline metrics (independent code).
    isj = float(np.sum(trajectory_metrics(d.trajectory).integrated_squared_jerk))
    assert d.objective.jerk == pytest.approx(isj, rel=1e-6)


def test_design_path_error_matches_dense_evaluation(tmp_path):
    spec = load_problem(_small_painting(str(tmp_path)))
    d = design_reference(spec, "quintic", placement="uniform")
    t = np.linspace(0, d.duration_s, 60001)
    q = d.trajectory(t)
    arm = dynamics.planar_arm(masses=[5, 3], lengths=list(spec.robot.lengths))
    tips = np.asarray(arm.tip.map(len(q))(q.T)).T
    e2 = np.sum((tips - sample_path(spec.path, t)) ** 2, axis=1)
    bounds = np.concatenate([[0.0], np.cumsum(spec.path.durations_s)])
    dense = 0.0
    for p in range(3):
        sel = (t >= bounds[p]) & (t < bounds[p + 1])
        dense += spec.trajectory.importance[p] * e2[sel].mean()
    assert d.objective is not None
    assert d.objective.path_error == pytest.approx(dense, rel=5e-3)


def test_optimized_placement_beats_uniform_and_nonuniform(tmp_path):
    spec = load_problem(_small_painting(str(tmp_path)))
    fixed = [design_reference(spec, "cubic", placement=p) for p in ("uniform", "nonuniform")]
    opt = design_reference(spec, "cubic", placement="optimized")
    assert opt.placement == "optimized" and opt.solver is not None and opt.solver.success
    for d in fixed:
        assert opt.objective.total < d.objective.total
    # Knots on the part boundaries stay there; the others moved.
    assert {1.0, 5.0} <= set(np.round(opt.knot_times, 9))
    assert not np.allclose(opt.knot_times, fixed[1].knot_times)


def test_infeasible_torque_limit_names_the_limit(tmp_path):
    spec = load_problem(
        _variant(
            tmp_path,
            {
                "torque_Nm = [400.0, 200.0]": "torque_Nm = [20.0, 10.0]",
                "control_points = [3, 20, 3]": "control_points = [2, 8, 2]",
            },
        )
    )
    with pytest.raises(SolverError, match="torque") as info:
        design_reference(spec, "cubic", placement="nonuniform")
    assert info.value.status is not None and "Succeeded" not in info.value.status


def test_waypoint_outside_workspace_names_it(tmp_path):
    spec = load_problem(_variant(tmp_path, {"[1.4, 1.0],": "[1.9, 1.0],"}))
    with pytest.raises(InputError, match=r"\[path\]\.waypoints 4 = \(1.9, 1\) m"):
        design_reference(spec, "cubic", solve=False)


# ------------------------------------------------------------------------------------------
# Dwell means rest


def _dwell_check(spec, traj, step=1e-4):
    """Largest tip distance from the waypoint and largest |dq| over every dwell window."""
    arm = dynamics.arm_from_parameters(spec.robot.parameters())
    w = np.asarray(spec.path.waypoints)
    err = speed = 0.0
    for t0, t1, k in dwell_windows(spec.path):
        t = np.append(np.arange(t0, t1, step), t1)
        q = traj(t, 0)
        tips = np.asarray(arm.tip.map(t.size)(q.T)).T
        err = max(err, float(np.max(np.linalg.norm(tips - w[k], axis=1))))
        speed = max(speed, float(np.max(np.abs(traj(t, 1)))))
    return err, speed


def test_knot_layout_puts_each_dwell_on_a_segment_of_its_own():
    for task in ("welding", "palletizing"):
        path = load_problem(ROOT / "rcopt" / "problems" / f"{task}.toml").path
        windows = dwell_windows(path)
        assert len(windows) == {"welding": 5, "palletizing": 2}[task]
        for placement in ("uniform", "nonuniform"):
            lay = knot_layout(path, [3, 20, 3], placement)
            assert np.all(np.diff(lay.t) > 0) and lay.t[-1] == pytest.approx(6.0)
            rests = np.flatnonzero(lay.rest)
            assert [(lay.t[m], lay.t[m + 1], lay.rest_waypoint[m]) for m in rests] == windows
    # Without dwells: the knots of knot_times.
    path = load_problem(PAINTING).path
    for placement in ("uniform", "nonuniform"):
        lay = knot_layout(path, [3, 20, 3], placement)
        t, part = knot_times(path.durations_s, [3, 20, 3], placement)
        np.testing.assert_array_equal(lay.t, t)
        np.testing.assert_array_equal(lay.part, part)
        assert not lay.rest.any()


@pytest.mark.parametrize("task", ["welding", "palletizing"])
@pytest.mark.parametrize("method", ["cubic", "improved", "quintic", "rational"])
def test_dwell_is_a_rest_at_the_waypoint(task, method):
    spec = load_problem(ROOT / "rcopt" / "problems" / f"{task}.toml")
    d = design_reference(spec, method, solve=method != "rational")
    err, speed = _dwell_check(spec, d.trajectory)
    assert err < 1e-9 and speed < 1e-9, (err, speed)
    if method != "rational":
        assert d.solver is not None and d.solver.success
        # The reported waypoint error is the dense one (here: ~0, the tool rests).
        assert d.objective.max_waypoint_error_m < 1e-9
        # Rest at start and end, and the limits hold.
        np.testing.assert_allclose(d.trajectory([0.0, d.duration_s], 1), 0.0, atol=1e-9)
        assert d.limits_met, d.max_limit_ratio


def test_reported_waypoint_error_is_measured_over_the_dwell():
    # One spline through the same knots (the design before dwells were rests) meets each
    # waypoint at the dwell's ends but wanders in between; the reported error sees that.
    spec = load_problem(ROOT / "rcopt" / "problems" / "welding.toml")
    d = design_reference(spec, "quintic", solve=False)
    wander = interpolate(d.knot_times, d.joint_points, "quintic")
    arm = dynamics.arm_from_parameters(spec.robot.parameters())
    dense, _ = _dwell_check(spec, wander, step=spec.simulation.sample_time_s)
    assert dense > 1e-3
    assert _waypoint_error(spec, wander, arm, 1.0) == pytest.approx(dense, rel=1e-9)
    assert _waypoint_error(spec, d.trajectory, arm, 1.0) < 1e-9


# ------------------------------------------------------------------------------------------
# Limits between the NLP's sample points; infeasible limits; solver settings


def _tight_acceleration(tmp_path, extra=""):
    return load_problem(
        _variant(
            tmp_path,
            {
                **SMALL,
                "acceleration_rad_s2 = [20.0, 20.0]": "acceleration_rad_s2 = [8.0, 8.0]",
                "[design.limits]": f"[design.solver]\n{extra}\n\n[design.limits]",
            },
            f"tight{len(extra)}.toml",
        )
    )


def test_dense_limit_check_is_tightened_until_it_holds(tmp_path):
    # Without the tightening rounds the improved spline's acceleration exceeds the limit
    # between the NLP's sample points (ratio about 1.09); with them it holds on the dense grid.
    loose = design_reference(
        _tight_acceleration(tmp_path, "limit_rounds = 0"), "improved", placement="nonuniform"
    )
    assert loose.max_limit_ratio > 1.05 and not loose.limits_met
    assert loose.solver.probes == ()
    spec = _tight_acceleration(tmp_path)
    d = design_reference(spec, "improved", placement="nonuniform")
    assert d.solver.success and d.solver.limit_rounds >= 1
    assert d.max_limit_ratio <= 1.0 + 1e-6 and d.limits_met
    # The design records its extra limit points: one segment each, inside the segment.
    segments = [m for m, _ in d.solver.probes]
    assert segments and len(set(segments)) == len(segments)
    assert all(0 <= m < d.knot_times.size - 1 and 0.0 <= s <= 1.0 for m, s in d.solver.probes)
    # Independent dense check on a finer grid than the design's (0.1 ms).
    t = np.linspace(0.0, d.duration_s, 60001)
    assert np.max(np.abs(d.trajectory(t, 2))) <= 8.0 * (1 + 1e-4)
    # The objective pays for it, but the design is still a design.
    assert d.objective.total >= loose.objective.total


def test_infeasible_velocity_limit_names_the_key_in_one_line(tmp_path):
    import os
    import subprocess
    import sys

    text = PAINTING.read_text().replace(
        "velocity_rad_s = [3.0, 3.0]", "velocity_rad_s = [0.5, 0.5]"
    )
    task = tmp_path / "tight.toml"
    task.write_text(text)
    done = subprocess.run(
        [sys.executable, "-m", "rcopt", "design", "--task", str(task), "--out",
         str(tmp_path / "out")],
        capture_output=True, text=True, env=os.environ.copy(), timeout=300,
    )
    assert done.returncode == 2, done.stderr
    errors = [ln for ln in done.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and "Traceback" not in done.stderr, done.stderr
    assert "[design.limits].velocity_rad_s = [0.5, 0.5]" in errors[0]
    assert "waypoint constraint" not in errors[0]
    assert re.search(r"at least 1\.41\d* rad/s", errors[0]), errors[0]
    assert not (tmp_path / "out").exists()


def test_infeasible_acceleration_limit_is_named(tmp_path):
    spec = load_problem(
        _variant(tmp_path, {"acceleration_rad_s2 = [20.0, 20.0]": "acceleration_rad_s2 = 1.0"})
    )
    with pytest.raises(InputError, match=r"\[design\.limits\]\.acceleration_rad_s2 = \[1\.0, "
                       r"1\.0\]; joint 1 .* at least 2\.8\d* rad/s\^2"):
        design_reference(spec, "quintic")


def test_failed_design_returns_the_iterate_when_asked(tmp_path):
    spec = load_problem(
        _variant(
            tmp_path,
            {
                "torque_Nm = [400.0, 200.0]": "torque_Nm = [20.0, 10.0]",
                "control_points = [3, 20, 3]": "control_points = [2, 8, 2]",
            },
        )
    )
    d = design_reference(spec, "cubic", placement="nonuniform", raise_on_failure=False)
    assert d.solver is not None and not d.solver.success
    assert "Succeeded" not in d.solver.status and "torque" in d.solver.message
    assert d.joint_points.shape == (d.knot_times.size, 2)


def test_design_solver_settings_are_read_and_used(tmp_path):
    spec = load_problem(PAINTING)
    s = spec.design.solver
    assert (s.max_iter, s.tol, s.acceptable_tol, s.samples_per_segment) == (500, 1e-8, 1e-6, 6)
    assert (s.min_knot_spacing_fraction, s.time_scale_bounds) == (0.2, (0.5, 2.0))
    assert s.limit_rounds == 3
    spec = load_problem(
        _variant(tmp_path, {**SMALL, "[design.limits]": "[design.solver]\nmax_iter = 2\n\n"
                            "[design.limits]"}, "few.toml")
    )
    d = design_reference(spec, "cubic", placement="nonuniform", raise_on_failure=False)
    assert d.solver.iterations == 2 and d.solver.status == "Maximum_Iterations_Exceeded"
    with pytest.raises(SolverError, match="max_iter"):
        design_reference(spec, "cubic", placement="nonuniform")
    bad = load_problem(
        _variant(tmp_path, {"[design.limits]": "[design.solver]\ntime_scale_bounds = [1.5, 2.0]"
                            "\n\n[design.limits]"}, "bad.toml")
    )
    with pytest.raises(InputError, match=r"\[design.solver\]\.time_scale_bounds = \[1.5, 2.0\]"):
        design_reference(bad, "cubic")


def test_comparing_placements_costs_one_solve_per_placement(tmp_path, monkeypatch):
    from rcopt import pipeline, trajectory

    spec = load_problem(_small_painting(str(tmp_path)))
    calls: list[bool] = []
    solve = trajectory._solve_design

    def counting(model, layout, tau0, Q0, *, free_knots, **kwargs):
        calls.append(free_knots)
        return solve(model, layout, tau0, Q0, free_knots=free_knots, **kwargs)

    monkeypatch.setattr(trajectory, "_solve_design", counting)
    used = design_reference(spec, "cubic", placement="nonuniform")
    assert calls == [False]
    out = pipeline._compare_placements(spec, "cubic", used, 1.0)
    assert list(out) == ["uniform", "nonuniform", "optimized"]
    assert calls == [False, False, True]  # uniform, then optimized; nonuniform reused
    assert out["nonuniform"].objective == used.objective
    assert out["optimized"].objective.total < min(
        out[p].objective.total for p in ("uniform", "nonuniform")
    )
    # An optimized design carries its starting points: comparing it solves nothing more.
    opt = design_reference(spec, "cubic", placement="optimized")
    assert [s.placement for s in opt.starts] == ["nonuniform", "uniform"]
    n = len(calls)
    out2 = pipeline._compare_placements(spec, "cubic", opt, 1.0)
    assert len(calls) == n and list(out2) == ["uniform", "nonuniform", "optimized"]
    assert out2["optimized"].objective.total == pytest.approx(out["optimized"].objective.total)


def test_design_nlp_is_built_once_per_knot_structure(tmp_path, monkeypatch):
    from rcopt import trajectory

    spec = load_problem(_small_painting(str(tmp_path)))
    builds: list[bool] = []
    init = trajectory._DesignNLP.__init__

    def counting(self, *args, **kwargs):
        builds.append(kwargs["free_knots"])
        init(self, *args, **kwargs)

    monkeypatch.setattr(trajectory._DesignNLP, "__init__", counting)
    trajectory._design_model.cache_clear()
    first = design_reference(spec, "quintic", placement="nonuniform")
    again = design_reference(load_problem(spec.source), "quintic", placement="nonuniform")
    assert builds == [False]  # the second design re-solved the same parametric NLP
    np.testing.assert_allclose(again.joint_points, first.joint_points, rtol=0, atol=1e-12)
    # The model of this knot structure holds that one NLP (knot times, coefficient map and
    # fixed points are its parameters).
    model = trajectory._design_model(spec, "quintic", (-1,) * (first.knot_times.size - 1))
    assert len(model.nlps) == 1


def test_tightening_rounds_resolve_the_same_nlp(tmp_path, monkeypatch):
    # The extra limit points of a tightening round are parameters of the NLP built for the
    # first solve (switched on by their bounds), so no round builds another NLP.
    from rcopt import trajectory

    builds: list[bool] = []
    init = trajectory._DesignNLP.__init__

    def counting(self, *args, **kwargs):
        builds.append(kwargs["free_knots"])
        init(self, *args, **kwargs)

    monkeypatch.setattr(trajectory._DesignNLP, "__init__", counting)
    trajectory._design_model.cache_clear()
    d = design_reference(_tight_acceleration(tmp_path), "improved", placement="nonuniform")
    assert d.solver.success and d.solver.limit_rounds >= 1 and d.limits_met
    assert builds == [False]


def test_fixed_knot_nlp_is_sparse_per_segment(tmp_path):
    # With the spline coefficients as variables, a limit row depends on one segment's
    # coefficients and the Lagrangian's Hessian is block diagonal in them (plus the
    # waypoints' terms): IPOPT's derivatives and linear algebra stay cheap.
    from rcopt import trajectory

    spec = load_problem(_small_painting(str(tmp_path)))
    trajectory._design_model.cache_clear()
    d = design_reference(spec, "quintic", placement="uniform")
    model = trajectory._design_model(spec, "quintic", (-1,) * (d.knot_times.size - 1))
    (nlp,) = model.nlps.values()
    jac = nlp.solver.get_function("nlp_jac_g").sparsity_out(1)
    rows = np.bincount(np.asarray(jac.get_triplet()[0]), minlength=jac.size1())
    start = 0
    per_row = {}
    for name, size, _, _ in nlp.labels:
        per_row[name] = int(rows[start : start + size].max()) if size else 0
        start += size
    coef = (model.K + 1) * spec.n_joints
    assert per_row["velocity"] <= coef and per_row["acceleration"] <= coef
    hess = nlp.solver.get_function("nlp_hess_l").sparsity_out(0)
    n_seg = d.knot_times.size - 1
    assert hess.nnz() <= n_seg * coef**2 + 4 * coef**2 * len(model.corners)


# ------------------------------------------------------------------------------------------
# Moving knots: the spline's local equations, a sparse NLP, warm-started rounds
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["cubic", "improved", "quintic"])
@pytest.mark.parametrize("rest", [(), (3,), (1,)])
def test_spline_conditions_are_the_construction(method, rest):
    # The local equations the moving-knot NLP imposes on its coefficient variables are square,
    # of full rank, and met by rcopt.splines.interpolate's coefficients (stretch by stretch
    # between rests): their one solution is the spline the fixed-knot NLP and the report use.
    import casadi as ca

    from rcopt import trajectory
    from rcopt.path import KnotLayout

    rng = np.random.default_rng(11)
    n, n_seg = 2, 9
    flags = np.zeros(n_seg, dtype=bool)
    flags[list(rest)] = True
    cond, cubic = trajectory._spline_conditions(method, flags, n)
    tau = np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 1.0, n_seg))])
    Q = rng.normal(size=(n_seg + 1, n))
    Q[np.flatnonzero(flags) + 1] = Q[np.flatnonzero(flags)]
    sigma = 1.3
    K = {"cubic": 3, "improved": 6, "quintic": 5}[method]
    blocks = []
    for kind, i0, i1 in KnotLayout.runs_of(flags):
        if kind == "rest":
            blocks.append(np.vstack([Q[i0 : i0 + 1], np.zeros((K, n))]))
            continue
        piece = interpolate(sigma * tau[i0 : i1 + 1], Q[i0 : i1 + 1], method=method)
        blocks += list(piece.coefficients)
    C = np.hstack(blocks)
    P = np.asarray(cubic(tau, Q, sigma))
    assert P.shape == ((4 if method == "improved" else 0), n_seg * n)
    r = np.asarray(cond(tau, Q, sigma, C, P)).ravel()
    assert np.max(np.abs(r)) < 1e-12 * (1.0 + np.abs(C).max()) * C.shape[0]
    Cs, Ps = ca.SX.sym("C", *C.shape), ca.SX.sym("P", *P.shape)
    z = ca.vertcat(ca.vec(Cs), ca.vec(Ps))
    jac = np.asarray(ca.evalf(ca.jacobian(cond(ca.DM(tau), ca.DM(Q), sigma, Cs, Ps), z)))
    assert jac.shape == (z.numel(), z.numel())
    assert np.linalg.matrix_rank(jac) == z.numel()


def test_moving_knot_nlp_is_sparse(tmp_path):
    # With the coefficients as variables tied by local equations, the Lagrangian's Hessian of
    # the knot-moving NLP is sparse (the spline construction made it dense in every knot:
    # 27 261 of 281^2 entries on painting cubic before, 1 625 after).
    from rcopt import trajectory

    spec = load_problem(_small_painting(str(tmp_path)))
    layout = knot_layout(spec.path, spec.trajectory.control_points, "uniform")
    model = trajectory._design_model(spec, "cubic", tuple(int(k) for k in layout.rest_waypoint))
    _, q0 = trajectory._initial_points(spec, layout)
    nlp = trajectory._DesignNLP(model, layout, layout.t, q0, free_knots=True)
    hess = nlp.solver.get_function("nlp_hess_l").sparsity_out(0)
    n_x = nlp.lbx.size
    n_seg = layout.t.size - 1
    coef = (model.K + 1) * spec.n_joints
    # per segment: its coefficients and two knot times, squared, and the corners' terms
    assert hess.nnz() <= n_seg * (coef + 2) ** 2 + len(model.corners) * 2 * (coef + 2) ** 2
    assert hess.nnz() < 0.2 * n_x**2


class _FirstFreeSolve(Exception):
    pass


def test_optimized_placement_starts_with_the_extra_limit_points_of_its_start(
    tmp_path, monkeypatch
):
    # The knot-moving NLP's first solve has the extra limit points of the fixed design it
    # starts from switched on (rcopt.trajectory._START_PROBES), in the same segments at the
    # same fractions.
    from rcopt import trajectory

    spec = _tight_acceleration(tmp_path)
    starts = [design_reference(spec, "improved", placement=p) for p in ("nonuniform", "uniform")]
    best = min(starts, key=lambda d: d.objective.total)
    assert best.solver.probes
    seen = []

    def first_free(self, x0, factors, probes=(), lam=None):
        assert self.free_knots
        seen.append((tuple(probes), tuple(int(m) for m in self.probe_segments)))
        raise _FirstFreeSolve

    monkeypatch.setattr(trajectory._DesignNLP, "solve", first_free)
    with pytest.raises(_FirstFreeSolve):
        design_reference(spec, "improved", placement="optimized", reuse=starts)
    assert seen == [(best.solver.probes, tuple(sorted(m for m, _ in best.solver.probes)))]
    monkeypatch.setattr(trajectory, "_START_PROBES", False)
    seen.clear()
    with pytest.raises(_FirstFreeSolve):
        design_reference(spec, "improved", placement="optimized", reuse=starts)
    assert seen == [((), ())]


_PREVIOUS_ROUND = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-3,
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
}


@pytest.mark.slow
def test_moving_knot_rounds_start_from_the_last_solution(tmp_path, monkeypatch):
    # A tightening round with moving knots starts IPOPT from the last round's solution with a
    # small barrier parameter and IPOPT's own slacks and multipliers (_WARM_ROUND): the same
    # design as from the last multipliers with the slacks pushed 1e-9 into the bounds (the
    # options before), in fewer iterations; both meet the limits on the dense grid.
    from rcopt import trajectory

    calls: list[tuple[bool, bool, bool, np.ndarray, np.ndarray]] = []
    solve = trajectory._DesignNLP.solve

    def recording(self, x0, factors, probes=(), lam=None):
        out = solve(self, x0, factors, probes, lam)
        if self.free_knots:
            calls.append((self.warm, lam is not None, int(out[2]["iter_count"]), x0, out[0]))
        return out

    monkeypatch.setattr(trajectory._DesignNLP, "solve", recording)
    monkeypatch.setattr(trajectory, "_START_PROBES", False)
    spec = _tight_acceleration(tmp_path)
    starts = [design_reference(spec, "improved", placement=p) for p in ("nonuniform", "uniform")]
    designs, rounds = {}, {}
    for name, options in (("new", trajectory._WARM_ROUND), ("previous", _PREVIOUS_ROUND)):
        monkeypatch.setattr(trajectory, "_WARM_ROUND", options)
        calls.clear()
        d = designs[name] = design_reference(spec, "improved", placement="optimized", reuse=starts)
        assert d.solver.success and d.limits_met
        assert len(calls) == d.solver.limit_rounds + 1 >= 2
        assert calls[0][:2] == (False, False)
        assert all(c[0] and c[1] == (name == "previous") for c in calls[1:])
        # each round starts from the last one's solution
        assert all(
            np.array_equal(b[3], a[4]) for a, b in zip(calls[:-1], calls[1:], strict=True)
        )
        rounds[name] = sum(c[2] for c in calls[1:])
    new, previous = designs["new"], designs["previous"]
    assert new.objective.total == pytest.approx(previous.objective.total, rel=1e-7)
    np.testing.assert_allclose(new.knot_times, previous.knot_times, atol=1e-5)
    assert rounds["new"] < rounds["previous"]


@pytest.mark.slow
def test_moving_knot_rounds_start_near_the_last_solution(tmp_path, monkeypatch):
    # A tightening round with moving knots starts with barrier 1e-6 and the slacks pushed only
    # 1e-6 into the bounds (_WARM_ROUND): the same design as with barrier 1e-4 and IPOPT's
    # default pushes (1e-2, the options before), in fewer iterations of the rounds; both meet
    # the limits on the dense grid. A round's NLP gets those options, the first solve not.
    from rcopt import trajectory

    assert trajectory._WARM_ROUND["ipopt.bound_push"] == trajectory._WARM_PUSH <= 1e-4
    iters: list[tuple[bool, int]] = []
    solve = trajectory._DesignNLP.solve

    def recording(self, x0, factors, probes=(), lam=None):
        out = solve(self, x0, factors, probes, lam)
        if self.free_knots:
            iters.append((self.warm, int(out[2]["iter_count"])))
        return out

    monkeypatch.setattr(trajectory._DesignNLP, "solve", recording)
    spec = _tight_acceleration(tmp_path)
    starts = [design_reference(spec, "improved", placement=p) for p in ("nonuniform", "uniform")]
    designs, rounds = {}, {}
    for name, options in (("new", trajectory._WARM_ROUND), ("before", {"ipopt.mu_init": 1e-4})):
        monkeypatch.setattr(trajectory, "_WARM_ROUND", options)
        iters.clear()
        d = designs[name] = design_reference(spec, "improved", placement="optimized", reuse=starts)
        assert d.solver.success and d.limits_met and d.solver.limit_rounds >= 1
        assert [w for w, _ in iters] == [False] + [True] * d.solver.limit_rounds
        rounds[name] = sum(n for w, n in iters if w)
    new, before = designs["new"], designs["before"]
    assert new.objective.total == pytest.approx(before.objective.total, rel=1e-7)
    np.testing.assert_allclose(new.knot_times, before.knot_times, atol=1e-5)
    assert rounds["new"] < rounds["before"]


# ------------------------------------------------------------------------------------------
# The design NLP of a URDF arm
# ------------------------------------------------------------------------------------------


def _ur5(tmp_path: Path, *edits: tuple[str, str]) -> object:
    pytest.importorskip("urdf_parser_py")
    src = ROOT / "rcopt" / "problems"
    text = (src / "ur5_painting.toml").read_text()
    for old, new in edits:
        assert old in text
        text = text.replace(old, new)
    (tmp_path / "robots").mkdir(exist_ok=True)
    (tmp_path / "robots" / "ur5.urdf").write_text((src / "robots" / "ur5.urdf").read_text())
    path = tmp_path / "ur5_small.toml"
    path.write_text(text)
    return load_problem(path)


def test_timed_rotation_is_path_iks_slerp(tmp_path):
    # The orientation the design NLP tracks, R_d(t) as a CasADi expression (a product of
    # Rodrigues rotations), equals the one rcopt.ik.path_ik solves for (scipy's Slerp).
    import casadi as ca

    from rcopt import trajectory
    from rcopt.arms import model_arm
    from rcopt.ik import path_ik

    spec = _ur5(tmp_path)
    res = path_ik(spec, model_arm(spec))
    t = ca.SX.sym("t")
    R_of = ca.Function("R_d", [t], [trajectory._timed_rotation_expr(spec, t)])
    err = max(
        float(np.max(np.abs(np.asarray(R_of(tk)) - Rk)))
        for tk, Rk in zip(res.t, res.rotations, strict=True)
    )
    assert err < 1e-12
    assert not np.allclose(res.rotations[0], res.rotations[len(res.t) // 2])


@pytest.mark.slow
def test_urdf_arm_goes_through_the_design_nlp(tmp_path):
    # ur5_painting with fewer knots: the reference of a 6-joint URDF arm is designed by the
    # NLP (it refused before): it meets the process waypoints, the URDF's joint limits and
    # [design.limits] on the dense grid, and its objective is below that of the inverse
    # kinematics at the knots, interpolated (the NLP's starting point).
    from rcopt import trajectory

    spec = _ur5(tmp_path, ("control_points = [3, 20, 3]", "control_points = [2, 12, 2]"))
    d = design_reference(spec, "cubic", placement="nonuniform")
    assert d.solver is not None and d.solver.success and d.limits_met
    assert d.joint_points.shape == (d.knot_times.size, 6) and d.task_points.shape[1] == 3
    assert d.objective.max_waypoint_error_m < 1e-9
    arm = trajectory.model_arm(spec)
    assert np.all(d.joint_points >= np.asarray(arm.limits.lower) - 1e-9)
    assert np.all(d.joint_points <= np.asarray(arm.limits.upper) + 1e-9)
    # The NLP's start, the inverse kinematics at the knots interpolated, misses the process
    # waypoints between the knots by centimetres.
    ik_only = design_reference(spec, "cubic", placement="nonuniform", solve=False)
    layout = knot_layout(spec.path, spec.trajectory.control_points, "nonuniform")
    model = trajectory._design_model(spec, "cubic", tuple(int(k) for k in layout.rest_waypoint))
    start = model.objective(ik_only.knot_times, ik_only.joint_points, 1.0)
    assert start.max_waypoint_error_m > 1e-2
    assert d.solver.initial_objective == pytest.approx(start.total, rel=1e-9)
    # The path error holds the orientation term: the tool's orientation at the knots is
    # within a few degrees of the path's.
    R = np.stack([np.asarray(arm.tip_rotation(q)) for q in d.joint_points])
    ang = [ik.rotation_angle(Rk, Rd) for Rk, Rd in zip(R, _path_rotations_at(spec, d), strict=True)]
    assert max(ang) < 0.1


def _path_rotations_at(spec, d):
    import casadi as ca

    from rcopt import trajectory

    t = ca.SX.sym("t")
    R_of = ca.Function("R_d", [t], [trajectory._timed_rotation_expr(spec, t)])
    return [np.asarray(R_of(tk)) for tk in d.knot_times]


def _moving_knot_nlps(tmp_path, method):
    from rcopt import trajectory

    spec = load_problem(_small_painting(str(tmp_path)))
    layout = knot_layout(spec.path, spec.trajectory.control_points, "nonuniform")
    model = trajectory._design_model(spec, method, tuple(int(k) for k in layout.rest_waypoint))
    _, q0 = trajectory._initial_points(spec, layout)
    return trajectory, model, layout, q0


def test_block_derivatives_are_casadis_own(tmp_path, monkeypatch):
    # IPOPT's derivative functions of the knot-moving NLP, assembled per constraint block
    # (rcopt.trajectory._block_solver), equal CasADi's own of the whole expanded graph
    # (gradient, constraint Jacobian, Lagrangian's Hessian) at a random point, extra limit
    # points included: two independent ways of differentiating the same NLP.
    trajectory, model, layout, q0 = _moving_knot_nlps(tmp_path, "cubic")
    rng = np.random.default_rng(14)
    fns = {}
    for mode in ("sx-blocks", "sx"):
        monkeypatch.setitem(trajectory._NLP_EVALUATION, "free", mode)
        nlp = trajectory._DesignNLP(
            model, layout, layout.t, q0, free_knots=True, probe_segments=[1, 4]
        )
        fns[mode] = (nlp, [nlp.solver.get_function(k) for k in
                           ("nlp_grad_f", "nlp_jac_g", "nlp_hess_l")])
    nlp = fns["sx"][0]
    x = nlp.x0 + 1e-3 * rng.standard_normal(nlp.x0.size)
    p = nlp.parameters([(1, 0.3), (4, 0.7)])
    lam_g = rng.standard_normal(nlp.lbg0.size)
    out = {}
    for mode, (_, (grad, jac, hess)) in fns.items():
        out[mode] = [
            np.asarray(grad(x, p)[1]).ravel(),
            np.asarray(jac(x, p)[1].full()),
            np.asarray(hess(x, p, 0.7, lam_g).full()),
        ]
    for a, b in zip(out["sx-blocks"], out["sx"], strict=True):
        assert a.shape == b.shape
        assert np.max(np.abs(a - b)) <= 1e-10 * max(1.0, np.max(np.abs(b)))
    assert fns["sx-blocks"][1][2].sparsity_out(0).is_triu()


def test_moving_knot_rounds_reuse_the_derivatives(tmp_path):
    # A tightening round with moving knots builds only the derivatives of its new block of
    # extra limit points; those of every other block are the first round's functions.
    trajectory, model, layout, q0 = _moving_knot_nlps(tmp_path, "cubic")
    first = trajectory._DesignNLP(model, layout, layout.t, q0, free_knots=True)
    base = dict(first.derivatives)
    second = trajectory._DesignNLP(
        model, layout, layout.t, q0, free_knots=True, probe_segments=[2], warm=True,
        reuse=first,
    )
    assert set(second.derivatives) == set(base) | {("probe", (2,))}
    assert all(second.derivatives[k] is base[k] for k in base)
    # another start point is another NLP: nothing is re-used
    other = trajectory._DesignNLP(
        model, layout, layout.t, q0 + 1e-3, free_knots=True, probe_segments=[2], reuse=first
    )
    assert all(other.derivatives[k] is not base[k] for k in base)


def test_optimized_design_is_that_of_casadis_own_derivatives(tmp_path, monkeypatch):
    # The optimized placement with the block derivatives is the design IPOPT finds with
    # CasADi's derivatives of the whole expanded NLP (main's before them): same knots, same J.
    from rcopt import trajectory

    spec = load_problem(_small_painting(str(tmp_path)))
    designs = {}
    for mode in ("sx-blocks", "sx"):
        monkeypatch.setitem(trajectory._NLP_EVALUATION, "free", mode)
        designs[mode] = design_reference(spec, "cubic", placement="optimized")
    new, old = designs["sx-blocks"], designs["sx"]
    assert new.solver.success and new.limits_met
    assert new.objective.total == pytest.approx(old.objective.total, rel=1e-9)
    np.testing.assert_allclose(new.knot_times, old.knot_times, atol=1e-6)
    assert new.objective.max_waypoint_error_m < 1e-9


def test_moving_knot_derivatives_with_common_subexpressions_eliminated(tmp_path, monkeypatch):
    # With rcopt.trajectory._CSE_TERMS (off by default) the knot-moving NLP's expanded terms
    # go through casadi.cse before their derivatives: fewer SX instructions, the same
    # gradient, Jacobian and Hessian (to rounding) at a random point, extra limit points
    # included.
    trajectory, model, layout, q0 = _moving_knot_nlps(tmp_path, "quintic")
    rng = np.random.default_rng(17)
    out, size = {}, {}
    for cse in (False, True):
        monkeypatch.setattr(trajectory, "_CSE_TERMS", cse)
        nlp = trajectory._DesignNLP(
            model, layout, layout.t, q0, free_knots=True, probe_segments=[1, 4]
        )
        if not cse:
            x = nlp.x0 + 1e-3 * rng.standard_normal(nlp.x0.size)
            p = nlp.parameters([(1, 0.3), (4, 0.7)])
            lam_g = rng.standard_normal(nlp.lbg0.size)
        grad, jac, hess = (nlp.solver.get_function(k)
                           for k in ("nlp_grad_f", "nlp_jac_g", "nlp_hess_l"))
        out[cse] = [np.asarray(grad(x, p)[1]).ravel(), np.asarray(jac(x, p)[1].full()),
                    np.asarray(hess(x, p, 0.7, lam_g).full())]
        size[cse] = sum(f.n_instructions() for fns in nlp.derivatives.values() for f in fns)
    assert size[True] < 0.97 * size[False]
    for a, b in zip(out[True], out[False], strict=True):
        assert a.shape == b.shape
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(b)))


def test_long_ipopt_solve_prints_a_heartbeat(tmp_path, capsys):
    # While IPOPT runs longer than heartbeat_s a line on stderr says so (0 here: at once, so
    # that the test needs no timing); nothing with None or an interval longer than the solve.
    from rcopt.trajectory import HEARTBEAT_S

    spec = load_problem(_small_painting(str(tmp_path)))
    design_reference(spec, "cubic", placement="uniform", heartbeat_s=None)
    design_reference(spec, "cubic", placement="uniform", heartbeat_s=1e6)
    assert "still running" not in capsys.readouterr().err
    d = design_reference(spec, "cubic", placement="uniform", heartbeat_s=0)
    assert d.solver.success
    err = capsys.readouterr().err
    assert re.search(
        r"^\[reference cubic\] \.\.\. IPOPT still running after \d+ s \(uniform placement\)$",
        err, re.M,
    ), err
    assert design_reference.__kwdefaults__["heartbeat_s"] == HEARTBEAT_S == 10.0
