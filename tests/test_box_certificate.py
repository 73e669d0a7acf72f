"""The certificate of a URDF arm over its joint box (rcopt.box_certificate).

Oracles: the planar arm written as a URDF against a dense theta2 sweep (rho is a function of
theta2 alone there); numeric Pinocchio (``pin``, its own URDF parser and CRBA) at random points
of a UR5 box; the mode split against rcopt.plant_lmi's error matrix (eigenvalues, and the
similarity itself for a random 6-joint pair); the mode Lyapunov matrix re-checked between the
ends of the rho range.
"""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest

from rcopt.box_certificate import (
    Claim,
    box_terms,
    certify_urdf_problem,
    eigen_bound,
    joint_box,
    mode_decay,
    mode_matrix,
    payload_inertia,
    prove_negative,
    trig_only_inputs,
)
from rcopt.problem import load_problem, problems_dir
from rcopt.urdf import urdf_arm

try:
    import pinocchio as pin
except ImportError:  # pragma: no cover
    pin = None

ROBOTS = problems_dir() / "robots"
UR5 = ROBOTS / "ur5.urdf"
PLANAR = ROBOTS / "planar2.urdf"
#: A pose of the painting task's branch (ik_start_rad of ur5_painting.toml)
POSE = np.array([3.14159, -1.0, 1.5, -0.5, 1.5708, 0.0])


def _narrow_ur5(tmp_path, half_width):
    """The UR5 with every joint limited to POSE +- half_width."""
    text = UR5.read_text()
    limits = iter(POSE)

    def repl(m):
        q = next(limits)
        return f'<limit lower="{float(q - half_width)!r}" upper="{float(q + half_width)!r}"'

    text = re.sub(r'<limit lower="[^"]*" upper="[^"]*"', repl, text)
    path = tmp_path / "ur5_narrow.urdf"
    path.write_text(text)
    return path


def test_trig_only_inputs_sees_polynomial_use():
    q = ca.SX.sym("q", 3)
    f = ca.Function("f", [q], [ca.vertcat(ca.sin(q[0]) * ca.cos(q[1]), q[2] * ca.cos(q[2]))])
    assert trig_only_inputs(f).tolist() == [True, True, False]
    arm = urdf_arm(UR5)
    assert trig_only_inputs(arm.M).all()


def test_joint_box_of_the_ur5_drops_the_base_joint_and_reduces_full_turns():
    arm = urdf_arm(UR5)
    plant = urdf_arm(UR5, mass_scale=[1.1] * 6, payload_mass=0.2, payload_offset=(0, 0, 0.03))
    box = joint_box(arm, plant)
    assert box.active == (1, 2, 3, 4, 5)  # M never depends on the first joint
    assert box.domain_lo == (-np.pi,) * 5 and box.domain_hi == (np.pi,) * 5
    assert "shoulder_pan_joint: M does not depend on it" in box.describe()


def test_planar_urdf_rho_range_contains_a_dense_sweep_and_is_tight():
    model = urdf_arm(PLANAR, gravity=(0.0, -9.81, 0.0))
    plant = urdf_arm(PLANAR, gravity=(0.0, -9.81, 0.0), mass_scale=[1.1, 1.1],
                     payload_mass=0.5, payload_offset=(0.0, 0.0, 0.0))
    box = joint_box(model, plant)
    assert box.active == (1,)
    q = ca.SX.sym("q", 2)
    terms = box_terms(model.M(q), plant.M(q), q, box)
    up = eigen_bound(terms, box, "upper", tolerance=1e-3, max_boxes=20_000)
    lo = eigen_bound(terms, box, "lower", tolerance=1e-3, max_boxes=20_000)
    assert up.proven and lo.proven
    th = np.linspace(-np.pi, np.pi, 20001)
    qs = np.vstack([np.zeros_like(th), th])
    Mn = np.asarray(model.M.map(th.size)(qs)).reshape(2, th.size, 2).transpose(1, 0, 2)
    Mp = np.asarray(plant.M.map(th.size)(qs)).reshape(2, th.size, 2).transpose(1, 0, 2)
    mu = np.linalg.eigvals(np.linalg.solve(Mn, Mp)).real
    assert lo.value <= mu.min() and mu.max() <= up.value
    assert up.value <= mu.max() * (1 + 1.1e-3) and lo.value >= mu.min() * (1 - 1.1e-3)


def test_prove_negative_finds_a_counterexample_of_a_false_claim():
    model = urdf_arm(PLANAR, gravity=(0.0, -9.81, 0.0))
    q = ca.SX.sym("q", 2)
    Mn = model.M(q)
    box = joint_box(model, model)
    terms = box_terms(Mn, Mn, q, box)
    lam_min = min(np.linalg.eigvalsh(np.asarray(model.M([0.0, t])))[0]
                  for t in np.linspace(-np.pi, np.pi, 721))
    # lambda_min(M) >= 1.01 lambda_min is false somewhere: the proof must say so
    proof, _ = prove_negative(terms, box, Claim(a=-1.0, b=0.0, s=1.01 * lam_min))
    assert not proof.proven and proof.counterexample is not None
    proof, _ = prove_negative(terms, box, Claim(a=-1.0, b=0.0, s=0.99 * lam_min))
    assert proof.proven


@pytest.mark.skipif(pin is None, reason="needs pinocchio (a test dependency)")
def test_ur5_box_rho_range_contains_pinocchio_samples(tmp_path):
    """On a UR5 box of +-0.1 rad about the painting pose the proof closes; rho from
    Pinocchio's CRBA (model, and plant with the scaled links and a point payload built in
    Pinocchio) at random points of the box lies in the proven range."""
    path = _narrow_ur5(tmp_path, 0.1)
    s, m_pay, off = 1.1, 0.2, np.array([0.0, 0.0, 0.03])
    model = urdf_arm(path)
    q = ca.SX.sym("q", 6)
    P = payload_inertia(model, m_pay, off, q)
    plant = urdf_arm(path, mass_scale=[s] * 6, payload_mass=m_pay, payload_offset=off)
    box = joint_box(model, plant)
    terms = box_terms(model.M(q), P, q, box)
    up = eigen_bound(terms, box, "upper", tolerance=1e-2, max_boxes=20_000)
    assert up.proven, up.reason
    rho_min, rho_max = 1.0 / (s + up.value), 1.0 / s
    pm = pin.buildModelFromUrdf(str(path))
    pp = pin.buildModelFromUrdf(str(path))
    for i in range(1, pp.njoints):
        I = pp.inertias[i]
        pp.inertias[i] = pin.Inertia(s * I.mass, I.lever, s * I.inertia)
    fid = pp.getFrameId("tool0")
    frame = pp.frames[fid]
    point = frame.placement.act(off)
    pp.inertias[frame.parentJoint] = pp.inertias[frame.parentJoint] + pin.Inertia(
        m_pay, point, np.zeros((3, 3)))
    dm, dp = pm.createData(), pp.createData()
    rng = np.random.default_rng(21)
    lo, hi = np.asarray(model.limits.lower), np.asarray(model.limits.upper)
    for _ in range(300):
        qq = rng.uniform(lo, hi)
        Mn = pin.crba(pm, dm, qq)
        Mp = pin.crba(pp, dp, qq)
        Mn, Mp = np.triu(Mn) + np.triu(Mn, 1).T, np.triu(Mp) + np.triu(Mp, 1).T
        rho = np.linalg.eigvals(np.linalg.solve(Mp, Mn)).real
        assert rho_min * (1 - 1e-12) <= rho.min() and rho.max() <= rho_max * (1 + 1e-12)


def test_mode_split_matches_the_plant_error_matrix():
    """Eigenvalues of rcopt.plant_lmi's error matrix (painting, observer A) are those of the
    modes; and for a random 6-joint pair the similarity T = blkdiag(V, V, M_n V) of the module
    docstring block-diagonalises the same matrix exactly."""
    from rcopt.plant_ilc import inertia_matrices
    from rcopt.plant_lmi import plant_error_system

    spec = load_problem(problems_dir() / "painting.toml")
    system = plant_error_system(spec)
    r = spec.robot
    t = spec.plant.resolved(r)
    model = inertia_matrices(r.masses, r.lengths, r.com or r.lengths, r.inertias)
    plant = inertia_matrices(t["masses"], t["lengths"], t["com"], t["inertias"])
    kw = {"Kp": spec.controller.Kp[0], "Kd": spec.controller.Kd[0],
          "observer_gain": spec.observer.gain[0]}
    for th in (-2.0, 0.3, 1.7):
        Mn = model[0] + np.cos(th) * model[1]
        Mp = plant[0] + np.cos(th) * plant[1]
        rho = np.linalg.eigvals(np.linalg.solve(Mp, Mn)).real
        want = np.sort_complex(np.concatenate([np.linalg.eigvals(mode_matrix(x, **kw))
                                               for x in rho]))
        got = np.sort_complex(np.linalg.eigvals(system.A_at(th)))
        assert np.allclose(got, want, rtol=1e-9, atol=1e-9)
    # n = 6: the matrix of the plant_lmi docstring, block-diagonalised by T
    rng = np.random.default_rng(4)
    n = 6
    X, Y = rng.normal(size=(2, n, n))
    Mn, Mp = X @ X.T + n * np.eye(n), Y @ Y.T + n * np.eye(n)
    Kp, Kd, k = 100.0, 20.0, 40.0
    Minv = np.linalg.inv(Mn)
    N = Mn @ np.linalg.inv(Mp)
    NdM = N @ (Mp - Mn)
    I, Z = np.eye(n), np.zeros((n, n))
    A = np.block([
        [Z, I, Z],
        [-Kp * I, -Kd * I, Minv],
        [-NdM * Kd * Kp, NdM * (Kp - Kd * Kd), -k * N + Kd * NdM @ Minv],
    ])
    # V: M_n-orthonormal eigenvectors of R = M_p^-1 M_n
    L = np.linalg.cholesky(Mn)
    Li = np.linalg.inv(L)
    rho, U = np.linalg.eigh(Li @ Mn @ np.linalg.inv(Mp) @ Mn @ Li.T)
    V = Li.T @ U
    assert np.allclose(V.T @ Mn @ V, I, atol=1e-10)
    T = np.block([[V, Z, Z], [Z, V, Z], [Z, Z, Mn @ V]])
    Ah = np.linalg.solve(T, A @ T)
    for i in range(n):
        idx = [i, n + i, 2 * n + i]
        blk = Ah[np.ix_(idx, idx)]
        assert np.allclose(blk, mode_matrix(rho[i], Kp=Kp, Kd=Kd, observer_gain=k), atol=1e-8)
        rest = np.delete(Ah[idx], idx, axis=1)
        assert np.max(np.abs(rest)) < 1e-8


def test_mode_decay_holds_between_the_ends():
    d = mode_decay(0.6, 1 / 1.1, Kp=100.0, Kd=20.0, observer_gain=40.0)
    assert d.certified and 0 < d.alpha < -d.abscissa
    for rho in np.linspace(0.6, 1 / 1.1, 41):
        A = mode_matrix(rho, Kp=100.0, Kd=20.0, observer_gain=40.0)
        assert np.linalg.eigvalsh(A.T @ d.P + d.P @ A + 2 * d.alpha * d.P)[-1] < 0
    # below rho = 0.1 the modes are unstable: no certificate
    assert not mode_decay(0.05, 1 / 1.1, Kp=100.0, Kd=20.0, observer_gain=40.0).certified


@pytest.mark.slow
def test_ur5_painting_verdict_says_what_is_not_proven():
    """With a small budget the rho proof does not close: the verdict is NOT CERTIFIED, names
    the box where it failed and by how much, and never claims more."""
    spec = load_problem(problems_dir() / "ur5_painting.toml")
    from rcopt.certificate import LEARNING_ACCURACY, LEARNING_MARGIN, SCOPE_NAMES

    cert = certify_urdf_problem(spec, scope="plant", scope_name=SCOPE_NAMES["plant"],
                                margin=LEARNING_MARGIN, accuracy=LEARNING_ACCURACY,
                                max_boxes=300)
    assert not cert.certified
    line = cert.verdict_line()
    assert line.startswith("NOT CERTIFIED for the plant of the file")
    assert "ISS-gain LMIs not covered for URDF arms" in line
    text = "\n".join(cert.reasons)
    assert "did not close" in text and "its proven largest eigenvalue is" in text
    assert "over the attained range" in text
    assert cert.rho is not None and cert.rho.rho_max == pytest.approx(1 / 1.1, rel=1e-15)
    files = cert.files()
    assert set(files) == {"certificate.json", "stability.md"}


def test_certificate_json_is_rechecked_from_its_own_numbers(tmp_path):
    """certificate.json alone (gains, rho range, P, alpha) re-checks the decay LMI in numpy at
    the ends of the rho range, with the mode matrix written out here from the docstring."""
    import json

    from rcopt.certificate import (
        LEARNING_ACCURACY,
        LEARNING_MARGIN,
        SCOPE_NAMES,
        verification_files,
    )

    spec = load_problem(problems_dir() / "ur5_painting.toml")
    cert = certify_urdf_problem(spec, scope="nominal", scope_name=SCOPE_NAMES["nominal"],
                                margin=LEARNING_MARGIN, accuracy=LEARNING_ACCURACY)
    data = json.loads(verification_files(cert)["certificate.json"])
    assert data["scope_key"] == "nominal" and data["rho"]["rho_min"] == 1.0
    g = data["parameters"]["gains"]
    P = np.array(data["decay"]["P"])
    alpha = data["decay"]["alpha"]
    assert data["decay"]["certified"] and alpha > 27.0  # nominal: the double pole at -30
    Kp, Kd, k = g["Kp"], g["Kd"], g["observer_gain"]
    for rho in (data["decay"]["rho_min"], data["decay"]["rho_max"]):
        A = np.array([[0, 1, 0], [-Kp, -Kd, 1],
                      [-(1 - rho) * Kd * Kp, (1 - rho) * (Kp - Kd**2), (1 - rho) * Kd - k * rho]])
        assert np.linalg.eigvalsh(P)[0] > 0
        assert np.linalg.eigvalsh(A.T @ P + P @ A + 2 * alpha * P)[-1] < 0
    # without a Q-filter and delta = 1 the symbol bound is a finite-horizon proof
    assert data["learning"]["verdict"] == "monotone" and data["learning"]["finite_horizon"]
    assert data["certified"] and data["verdict"].startswith("CERTIFIED for the nominal model")
    assert data["learning"]["lifted"] is None  # the symbol decides: no lifted bound computed


def test_q_filtered_urdf_arm_is_certified_by_the_lifted_bound():
    """With a Q-filter the symbol bound covers the bi-infinite operator only (before: NOT
    CERTIFIED, "long-horizon symbol only"); the finite-horizon lifted bound over the proven rho
    range (rho = 1, nominal) decides, on the trial's N samples, and the bound lies above the
    dense norm of the lifted mode operator (N = 600, a short trial: fast)."""
    import dataclasses
    import json

    from rcopt.certificate import LEARNING_ACCURACY, LEARNING_MARGIN, SCOPE_NAMES
    from rcopt.plant_ilc import lifted_mode_matrix, mode_loop

    spec = load_problem(problems_dir() / "ur5_painting.toml")
    filtered = dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc,
                                                                 q_filter_cutoff_hz=20.0))

    class Short:  # a trial of 0.6 s: the horizon the lifted bound covers
        duration_s = 0.6

    cert = certify_urdf_problem(filtered, scope="nominal", scope_name=SCOPE_NAMES["nominal"],
                                margin=LEARNING_MARGIN, accuracy=LEARNING_ACCURACY,
                                setup=Short())
    le = cert.learning
    assert le["verdict"] == "monotone" and le["certified"] and not le["finite_horizon"]
    lb = le["lifted"]
    assert lb["decided"] and lb["n_samples"] == 600 and lb["upper"] < 1.0 - LEARNING_MARGIN
    assert (lb["rho_min"], lb["rho_max"]) == (cert.rho.rho_min, cert.rho.rho_max) == (1.0, 1.0)
    g = cert.parameters["gains"]
    dense = float(np.linalg.norm(lifted_mode_matrix(
        mode_loop(1.0, **g, sample_time_s=1e-3), 600, delta=1, q_filter_cutoff_hz=20.0), 2))
    assert lb["lower"] <= dense * (1 + 1e-9) and dense <= lb["upper"]
    assert cert.certified and cert.verdict_line().startswith("CERTIFIED for the nominal model")
    assert "lifted operator on the trial's horizon" in dict(cert.coverage)["learning law"]
    data = json.loads(cert.files()["certificate.json"])
    assert data["learning"]["lifted"]["upper"] == lb["upper"]


def test_design_certifies_a_q_filtered_urdf_arm_on_the_designed_horizon():
    """With [design].free_duration the trial's duration is the designed one, not the file's:
    rcopt design's certificate of a URDF arm whose lifted bound decides (a Q-filter) covers
    the trial's N samples (before: the file's 6 s, N = 6000, whatever the trial was), and it
    is not computed ahead of the trial; without a Q-filter the symbol covers every horizon."""
    import dataclasses

    from rcopt import pipeline

    spec = load_problem(problems_dir() / "ur5_painting.toml")
    filtered = dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc,
                                                                 q_filter_cutoff_hz=20.0))
    free = dataclasses.replace(filtered, design=dataclasses.replace(filtered.design,
                                                                    free_duration=True))
    reads = pipeline._certificate_reads_the_reference
    assert reads(free, "nominal") and not reads(filtered, "nominal")
    assert not reads(dataclasses.replace(spec, design=free.design), "nominal")
    # another law's conditions are checked on the trial (law_conditions): after the best method
    assert reads(dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc, law="gradient")),
                 "nominal")

    class Designed:  # the trial of a reference whose duration IPOPT shortened to 0.6 s
        duration_s = 0.6

    box, note = pipeline._certify(free, setup=Designed(), scope="nominal", robustness=False)
    assert note == "" and box.learning["lifted"]["n_samples"] == 600
    assert "lifted operator on the trial's horizon" in dict(box.coverage)["learning law"]


@pytest.mark.slow
def test_rcopt_verify_ur5_painting_gives_a_scoped_verdict(tmp_path, capsys):
    from rcopt.cli import main

    out = tmp_path / "cert"
    assert main(["verify", "--task", "ur5_painting", "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "NOT CERTIFIED for the plant of the file" in text
    assert "if the range were proven" in text
    names = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert names == ["certificate.json", "stability.md"]
