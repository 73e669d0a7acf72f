"""Decay and gain LMIs over the uncertainty set (rcopt.set_lmi, rcopt.set_gain_lmi).

Oracles: W = M_n - M_n M_p^-1 M_n computed with numpy's inverse at thousands of random
(theta2, plant) pairs of painting_sweep.toml's box (each must lie in the proven polytope of its
cell), the Bernstein coefficients evaluated back at random points against the polynomials
they claim to represent, the error matrices of rcopt.plant_lmi at the plant whose W is used
(the W-form must equal them), the file's own input bounds at random plants of the box (the set's
bound must dominate them), a set containing frozen-unstable plants (must be refused), and for
the certified sweep set the LMI itself at random plants and configurations with the returned P.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import PAINTING, ROOT
from scipy.spatial import ConvexHull

from rcopt.certificate import _reference_samples, certify_problem
from rcopt.plant_lmi import (
    _A,
    _AB_gain,
    certify_plant_decay,
    plant_error_system,
    plant_input_bounds,
)
from rcopt.problem import load_problem
from rcopt.set_gain_lmi import _AB_of_W, _member, certify_set_gain, set_input_bounds
from rcopt.set_lmi import (
    ParameterBox,
    _bernstein_coefficients,
    _context,
    certify_set_decay,
    error_matrix_of_W,
    w_enclosure,
)

SWEEP = ROOT / "rcopt" / "problems" / "painting_sweep.toml"


def _W(ctx, c, p):
    M0, M1 = ctx.M(p)
    Mp = M0 + c * M1
    Mn = ctx.model[0] + c * ctx.model[1]
    return Mn - Mn @ np.linalg.inv(Mp) @ Mn, Mn, Mp


def test_the_polytope_of_W_contains_W_at_random_plants_and_configurations():
    spec = load_problem(SWEEP)
    box = ParameterBox.of(spec)
    ctx = _context(spec, 2.0)
    enc = w_enclosure(ctx, box)
    assert enc is not None and enc.degrees == (3, 1, 2, 1, 1, 2)
    assert np.all(enc.rounding < 1e-7) and np.all(enc.det_range[:, 0] > 0)
    rng = np.random.default_rng(3)
    outside, n = 0, 0
    for i in (0, 1, 23, 45, 67, 89, 90):
        eq = ConvexHull(enc.points[i]).equations  # unit normals: distance outside the facets
        lo, hi = ctx.c_ends[i]
        # random plants, and the box's vertices at both ends of the cell (where it is exact)
        draws = [(lo + rng.random() * (hi - lo), box.lower + rng.random(5) * (box.upper
                                                                             - box.lower))
                 for _ in range(600)] + [(c, p) for p in box.vertices() for c in (lo, hi)]
        for c, p in draws:
            W, _, _ = _W(ctx, c, p)
            x = np.array([W[0, 0], W[0, 1], W[1, 1]])
            outside += int(np.max(eq[:, :3] @ x + eq[:, 3]) > enc.rounding[i])
            n += 1
    assert n > 4000 and outside == 0
    # the polytope is not vacuous: its extent in each entry is within 25 % of the extent of W
    # at the vertices of (cell x box) and random plants, on the whole (unsplit) sweep box
    pts = enc.points[45]
    lo, hi = ctx.c_ends[45]
    draws = [(c, p) for p in box.vertices() for c in (lo, hi)] + [
        (lo + rng.random() * (hi - lo), box.lower + rng.random(5) * (box.upper - box.lower))
        for _ in range(2000)]
    samples = np.array([_W(ctx, c, p)[0][[0, 0, 1], [0, 1, 1]] for c, p in draws])
    span_hull = pts.max(axis=0) - pts.min(axis=0)
    span_true = samples.max(axis=0) - samples.min(axis=0)
    assert np.all(span_hull >= span_true) and np.all(span_hull <= 1.25 * span_true)


def test_bernstein_coefficients_reproduce_the_numerator_and_the_determinant():
    spec = load_problem(SWEEP)
    box = ParameterBox.of(spec)
    ctx = _context(spec, 2.0)
    coef, _, degrees, _ = _bernstein_coefficients(ctx, box)
    rng = np.random.default_rng(11)
    for i in (3, 50):
        lo, hi = ctx.c_ends[i]
        for _ in range(20):
            u = rng.random(6)
            c = lo + u[0] * (hi - lo)
            p = box.lower + u[1:] * (box.upper - box.lower)
            basis = []
            for t, n in zip(u, degrees, strict=True):
                basis.append(np.array([math.comb(n, j) * t**j * (1 - t) ** (n - j)
                                       for j in range(n + 1)]))
            val = coef[i]
            for b in basis:
                val = np.tensordot(b, val, axes=([0], [0]))
            _, Mn, Mp = _W(ctx, c, p)
            det = np.linalg.det(Mp)
            Num = det * Mn - Mn @ np.array([[Mp[1, 1], -Mp[0, 1]], [-Mp[1, 0], Mp[0, 0]]]) @ Mn
            np.testing.assert_allclose(val, [Num[0, 0], Num[0, 1], Num[1, 1], det],
                                       rtol=1e-9, atol=1e-9 * np.abs(det))


def test_error_matrices_in_W_equal_the_plant_error_matrices():
    spec = load_problem(SWEEP)
    ctx = _context(spec, 2.0)
    box = ParameterBox.of(spec)
    rng = np.random.default_rng(1)
    for _ in range(50):
        c = rng.uniform(-1, 1)
        p = box.lower + rng.random(5) * (box.upper - box.lower)
        W, Mn, Mp = _W(ctx, c, p)
        Mi = np.linalg.inv(Mn)
        for k in (ctx.k, None):
            np.testing.assert_allclose(error_matrix_of_W(Mi, W, ctx.Kp, ctx.Kd, k),
                                       _A(Mn, Mp, ctx.Kp, ctx.Kd, k), rtol=1e-9, atol=1e-8)
            A, B = _AB_of_W(Mi, W, ctx.Kp, ctx.Kd, k)
            A0, B0 = _AB_gain(Mn, Mp, ctx.Kp, ctx.Kd, k)
            np.testing.assert_allclose(A, A0, rtol=1e-9, atol=1e-8)
            np.testing.assert_allclose(B, B0, rtol=1e-9, atol=1e-10)


def test_a_set_with_frozen_unstable_plants_is_refused():
    # masses and inertias up to 15 times the model's: the frozen loop of the heaviest plant has
    # an eigenvalue in the right half plane at some theta2, so no decay rate holds on the set
    spec = load_problem(SWEEP)
    ctx = _context(spec, 2.0)
    rm = np.array([5.0, 3.0, 2.0, 5.0])
    box = ParameterBox(lower=np.concatenate([rm, [0.0]]), upper=np.concatenate([15 * rm, [0.0]]))
    th = np.linspace(0, math.pi, 91)
    M0, M1 = ctx.M(box.upper)
    worst = max(np.max(np.linalg.eigvals(_A(ctx.model[0] + math.cos(t) * ctx.model[1],
                                            M0 + math.cos(t) * M1, ctx.Kp, ctx.Kd,
                                            ctx.k)).real) for t in th)
    assert worst > 0
    c = certify_set_decay(spec, box=box, max_boxes=4)
    assert not c.certified and c.alpha == 0.0 and c.P is None
    assert "spectral abscissa" in c.reason


def test_set_input_bounds_dominate_every_plant_of_the_box():
    spec = load_problem(SWEEP)
    X, _ = _reference_samples(spec, None)
    dq, ddq = np.max(np.abs(X[1]), axis=1), np.max(np.abs(X[2]), axis=1)
    box = ParameterBox.of(spec)
    s = set_input_bounds(spec, dq, ddq, box=box)
    rng = np.random.default_rng(2)
    for E in (0.0, 0.5):
        top = s.bound(E)
        for _ in range(200):
            p = box.lower + rng.random(5) * (box.upper - box.lower)
            assert np.all(plant_input_bounds(_member(spec, p), dq, ddq).bound(E) <= top + 1e-12)
    # the plant of the file lies in the box: at its friction and base the set's bound is larger
    assert np.all(s.bound(0.0) >= plant_input_bounds(spec, dq, ddq).bound(0.0))
    assert any("com_offset" in x for x in s.not_covered)


def test_plant_scope_result_is_unchanged():
    spec = load_problem(PAINTING)
    report = certify_problem(spec)
    assert report.set_decay is None and report.certified
    ref = certify_plant_decay(plant_error_system(spec, grid_step_deg=2.0), tolerance=0.25)
    assert report.plant_decay.alpha == ref.alpha
    assert abs(ref.alpha - 4.4617) < 1e-3  # docs/stability.md section 6
    assert dict(report.coverage)["decay LMI"] == "plant of the file"


def _sampled_check(spec, box, P, T, alpha, k, rng, n=400):
    ctx = _context(spec, 2.0)
    Pv = np.diag(1 / T) @ P @ np.diag(1 / T)  # x^T Pv x = x'^T P x'
    worst = -math.inf
    for _ in range(n):
        p = box.lower + rng.random(5) * (box.upper - box.lower)
        th = rng.uniform(-math.pi, math.pi)
        M0, M1 = ctx.M(p)
        A = _A(ctx.model[0] + math.cos(th) * ctx.model[1], M0 + math.cos(th) * M1,
               ctx.Kp, ctx.Kd, k)
        L = A.T @ Pv + Pv @ A + 2 * alpha * Pv
        worst = max(worst, float(np.linalg.eigvalsh(0.5 * (L + L.T))[-1]))
    return worst


@pytest.mark.slow
def test_the_sweep_set_decay_is_certified_and_holds_at_random_plants():
    spec = load_problem(SWEEP)
    c = certify_set_decay(spec)
    assert c.certified and c.alpha > 1.0 and c.sampled_max_eig < 0 and c.worst_check < 0
    rng = np.random.default_rng(5)
    for s in c.sub_boxes:
        P = c.P if c.common_P else s.P
        assert _sampled_check(spec, s.box, P, c.scaling, s.alpha if not c.common_P else c.alpha,
                              _context(spec, 2.0).k, rng) < 0


@pytest.mark.slow
def test_the_sweep_set_gain_is_refused_at_the_fixed_point_with_its_inputs_named():
    # docs/plant-certificate.md "The gain LMI over the uncertainty set": the LMI has a P, but
    # the rate-error bound from the set's inputs (3.6 times the file's) has no fixed point
    spec = load_problem(SWEEP)
    X, _ = _reference_samples(spec, None)
    dq, ddq = np.max(np.abs(X[1]), axis=1), np.max(np.abs(X[2]), axis=1)
    c = certify_set_gain(spec, dq, ddq)
    assert not c.certified and c.gain.scope == "uncertainty set" and c.n_rows > 181
    assert "fixed point" in c.reason and "W0 = " in c.reason
    np.testing.assert_allclose(c.gain.input_scale, [325.69, 166.19], rtol=1e-4)


@pytest.mark.slow
def test_the_set_gain_on_a_single_plant_certifies_like_the_plant_of_the_file():
    # a box of zero width at the plant of the file: the W-form rows, the vertex maxima of the
    # inputs and the direct check certify the plant too. The bound is tighter than the plant's
    # own (measured 0.142 against 0.223 rad): the polytope follows W exactly across a cell, so
    # only the change of M_n^-1 is left in the between-grid radius
    from rcopt.certificate import PLANT_GAIN_GRID_STEP_DEG
    from rcopt.plant_lmi import certify_plant_gain, plant_gain_system

    spec = load_problem(PAINTING)
    t = spec.plant.resolved(spec.robot)
    p = np.array([*t["masses"], *t["inertias"], 0.0])
    X, _ = _reference_samples(spec, None)
    dq, ddq = np.max(np.abs(X[1]), axis=1), np.max(np.abs(X[2]), axis=1)
    c = certify_set_gain(spec, dq, ddq, box=ParameterBox(lower=p, upper=p),
                         alpha_fractions=(0.4,))
    ref = certify_plant_gain(plant_gain_system(spec, grid_step_deg=PLANT_GAIN_GRID_STEP_DEG),
                             plant_input_bounds(spec, dq, ddq))
    assert c.certified and ref.certified and c.sampled_max_eig < 0
    np.testing.assert_allclose(c.gain.input_scale, ref.input_scale, rtol=1e-12)
    assert np.all(c.gain.error_bound < ref.error_bound)
    assert np.all(c.gain.error_bound > 0.5 * ref.error_bound)
