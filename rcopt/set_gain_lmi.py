r"""Gain LMI of the plant's feedback loop over the uncertainty set (bounded friction, disturbance).

:func:`rcopt.plant_lmi.certify_plant_gain` proves, for the plant of the file, a decay rate and a
peak bound of the first trial's error with the exogenous torque w (friction, disturbance, base
motion, model error) as a bounded input. This module proves the same for every plant of the
box of ``[uncertainty]`` masses, inertias and payload (:class:`rcopt.set_lmi.ParameterBox`),
with friction, disturbance amplitude and base vibration at the largest values of their
``[uncertainty]`` ranges (docs/plant-certificate.md "The gain LMI over the uncertainty set").

**The system in W.** With ``W = M_n - M_n M_p^-1 M_n`` (the variable of :mod:`rcopt.set_lmi`),
``M_p^-1 = M_n^-1 - M_n^-1 W M_n^-1``, ``R = M_p^-1 M_n = I - M_n^-1 W``,
``N = M_n M_p^-1 = I - W M_n^-1`` and ``M_n - N M_n = W``, so the gain system's
``A = [[0, I, 0], [-R Kp, -R Kd, -M_p^-1], [K W Kp, K W Kd, -K N]]`` and
``B = [0; M_p^-1; K N]`` are affine in W at fixed ``M_n``. The LMI of
:func:`rcopt.plant_lmi.certify_plant_gain` is affine in (A, B), so it holds on the polytope of
W (:func:`rcopt.set_lmi.w_enclosure`, exact Bernstein/perspective hull per theta2 cell) if it
holds at its vertices; the change of ``M_n^-1`` over a cell at fixed W is the between-grid
radius (``r_A``, ``r_B``), independent of the box's width.

**The inputs.** Every plant-dependent term of :class:`rcopt.plant_lmi.PlantInputBounds` (the
gravity model error, the base's gravity and inertia terms, Coriolis, the inertia model error)
is a convex function of p (the absolute value of an affine function, or a nonnegative affine
one), so its maximum over the box is at a vertex: :func:`set_input_bounds` takes the largest
of each term over the box's vertices (each computed by
:func:`rcopt.plant_lmi.plant_input_bounds` for that plant, the payload folded into link 2
exactly as :func:`rcopt.sweep` does), so ``W(E)`` bounds ``|w|`` for every plant of the box.

Examples
--------
The inputs at zero rate error over painting_sweep.toml's set against its plant of the file
(reference peaks 2.2 / 1.2 rad/s and 17 / 10.7 rad/s^2), N m per joint:

>>> from rcopt.plant_lmi import plant_input_bounds
>>> from rcopt.problem import load_problem, problems_dir
>>> from rcopt.set_gain_lmi import set_input_bounds
>>> spec = load_problem(problems_dir() / "painting_sweep.toml")
>>> set_input_bounds(spec, [2.2, 1.2], [17.0, 10.7]).bound(0.0).round(1)
array([325.4, 165.8])
>>> plant_input_bounds(spec, [2.2, 1.2], [17.0, 10.7]).bound(0.0).round(1)
array([90.7, 44.3])
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from rcopt.errors import InputError
from rcopt.plant_lmi import (
    PlantGainCertificate,
    PlantGainSystem,
    PlantInputBounds,
    _AB_gain,
    certify_plant_gain,
    plant_gain_system,
    plant_input_bounds,
)
from rcopt.set_lmi import ParameterBox, _context, w_enclosure

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.problem import ProblemSpec

__all__ = [
    "set_input_bounds",
    "set_gain_system",
    "SetGainCertificate",
    "certify_set_gain",
    "SET_GAIN_GRID_STEP_DEG",
    "SET_GAIN_SAMPLES",
    "SET_GAIN_ALPHA_FRACTIONS",
]

#: theta2 grid step of the gain LMI over the set, degrees (on 2 degrees the between-grid term
#: leaves no P for painting_sweep's set even at alpha = 0.2 times the spectral bound).
SET_GAIN_GRID_STEP_DEG = 1.0

#: Decay rates tried, as fractions of the spectral bound over the rows (one solve each).
SET_GAIN_ALPHA_FRACTIONS = (0.2,)

#: Random plants of the box (besides its vertices) in the direct check of the accepted P.
SET_GAIN_SAMPLES = 40


def _member(spec: ProblemSpec, p: np.ndarray) -> ProblemSpec:
    """``spec`` with ``[plant]`` the box's plant p (payload folded into link 2), and friction,
    disturbance amplitude and base vibration at the largest values of ``[uncertainty]``."""
    u = spec.uncertainty
    t = spec.plant.resolved(spec.robot)
    masses, inertias = [float(p[0]), float(p[1])], [float(p[2]), float(p[3])]
    com = [float(c) for c in t["com"]]
    mL = float(p[4])
    if mL > 0:
        m, c, ln, i = masses[1], com[1], float(t["lengths"][1]), inertias[1]
        m_new = m + mL
        c_new = (m * c + mL * ln) / m_new
        inertias[1] = i + m * (c - c_new) ** 2 + mL * (ln - c_new) ** 2
        masses[1], com[1] = m_new, c_new
    fr = spec.plant.friction if spec.plant.friction is not None else spec.robot.friction
    d = spec.plant.disturbance
    base = spec.base
    if u is not None:
        if fr is not None:
            s = np.broadcast_to(np.asarray(u.friction_scale_max, float), (2,))
            scale = lambda v: None if v is None else tuple(float(x) * float(k)  # noqa: E731
                                                           for x, k in zip(v, s, strict=True))
            fr = dataclasses.replace(
                fr, coulomb_torque=scale(fr.coulomb_torque),
                viscous_coefficient=scale(fr.viscous_coefficient),
                breakaway_torque=scale(fr.breakaway_torque))
        if d is not None and u.disturbance_amplitude_max is not None:
            d = dataclasses.replace(d, amplitude=tuple(map(float, u.disturbance_amplitude_max)))
        if base is not None:
            base = dataclasses.replace(
                base,
                pitch_amplitude_rad=_larger(u.pitch_amplitude_max_rad, base.pitch_amplitude_rad),
                pitch_frequency_hz=_larger(u.pitch_frequency_max_hz, base.pitch_frequency_hz),
                heave_amplitude_m_s2=_larger(u.heave_amplitude_max_m_s2,
                                             base.heave_amplitude_m_s2))
        elif any(v for v in (u.pitch_amplitude_max_rad, u.heave_amplitude_max_m_s2)):
            raise InputError(f"{spec.source}: [uncertainty] gives base vibration ranges but the "
                             "file has no [base] section; expected one (docs/problem-format.md).")
    plant = dataclasses.replace(spec.plant, masses=tuple(masses), lengths=tuple(t["lengths"]),
                                com=tuple(com), inertias=tuple(inertias), friction=fr,
                                disturbance=d)
    return dataclasses.replace(spec, plant=plant, base=base)


def _larger(a: float | None, b: float) -> float:
    return float(b) if a is None else max(float(a), float(b))


def set_input_bounds(spec: ProblemSpec, dq_ref: np.ndarray, ddq_ref: np.ndarray, *,
                     box: ParameterBox | None = None) -> PlantInputBounds:
    """Bounds of the exogenous torque that hold for every plant of the box.

    Each term of :func:`rcopt.plant_lmi.plant_input_bounds` at every vertex of the box, the
    largest per term and joint: the plant-dependent terms are convex in p (module docstring),
    the others do not depend on p. Friction is scaled by ``[uncertainty].friction_scale_max``,
    the disturbance amplitude and the base's pitch amplitude and frequency and heave amplitude
    are the largest of their ranges (each bound grows with them).
    """
    box = ParameterBox.of(spec) if box is None else box
    parts = [plant_input_bounds(_member(spec, v), dq_ref, ddq_ref) for v in box.vertices()]
    out = {}
    for f in dataclasses.fields(PlantInputBounds):
        vals = [getattr(b, f.name) for b in parts]
        if f.name == "not_covered":
            out[f.name] = tuple(dict.fromkeys(x for v in vals for x in v)) + _not_covered(spec)
        elif isinstance(vals[0], np.ndarray):
            out[f.name] = np.max(np.stack(vals), axis=0)
        else:
            out[f.name] = max(vals)
    return PlantInputBounds(**out)


def _not_covered(spec: ProblemSpec) -> tuple[str, ...]:
    u = spec.uncertainty
    if u is None:
        return ()
    nc = []
    if any(abs(x) > 0 for x in (*(u.com_offset_min_m or ()), *(u.com_offset_max_m or ()))):
        nc.append("[uncertainty].com_offset_min_m / com_offset_max_m (the set's plants have "
                  "the [plant] centres of mass)")
    if u.noise_torque_std_max and any(u.noise_torque_std_max):
        nc.append("[uncertainty].noise_torque_std_max (white noise has no bound)")
    if any(v and any(v) for v in (u.q_noise_std_max, u.dq_noise_std_max)):
        nc.append("[uncertainty].q_noise_std_max / dq_noise_std_max (measurement noise)")
    return tuple(nc)


def _AB_of_W(Minv_n: np.ndarray, W: np.ndarray, Kp: np.ndarray, Kd: np.ndarray,
             k: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The gain system's (A, B) from W and ``M_n^-1`` (batched over W); equal to
    :func:`rcopt.plant_lmi._AB_gain` at the plant whose W it is (tests/test_set_lmi.py)."""
    n = W.shape[-1]
    Kp_, Kd_ = np.diag(Kp), np.diag(Kd)
    Mi = np.broadcast_to(Minv_n, W.shape)
    X = Mi - Mi @ W @ Mi
    R = np.eye(n) - Mi @ W
    nx = 3 * n if k is not None else 2 * n
    A = np.zeros(W.shape[:-2] + (nx, nx))
    B = np.zeros(W.shape[:-2] + (nx, n))
    A[..., :n, n : 2 * n] = np.eye(n)
    A[..., n : 2 * n, :n] = -R @ Kp_
    A[..., n : 2 * n, n : 2 * n] = -R @ Kd_
    B[..., n : 2 * n, :] = X
    if k is not None:
        K = np.diag(k)
        N = np.eye(n) - W @ Mi
        A[..., n : 2 * n, 2 * n :] = -X
        A[..., 2 * n :, :n] = K @ W @ Kp_
        A[..., 2 * n :, n : 2 * n] = K @ W @ Kd_
        A[..., 2 * n :, 2 * n :] = -K @ N
        B[..., 2 * n :, :] = K @ N
    return A, B


def set_gain_system(spec: ProblemSpec, *, box: ParameterBox | None = None,
                    grid_step_deg: float = SET_GAIN_GRID_STEP_DEG) -> PlantGainSystem:
    """The gain LMI's rows over a parameter box, stacked as one :class:`PlantGainSystem`.

    Row j is ``(A, B)`` at a theta2 grid point with W at a vertex of that cell's polytope, in
    the block scaling of the plant of the file (:func:`rcopt.plant_lmi.plant_gain_system`);
    ``radius_A``, ``radius_B`` bound the change of ``M_n^-1`` over the cell at fixed W plus the
    enclosure's rounding ball. If the LMI holds at every row it holds for every theta2 and
    every plant of the box.

    Raises
    ------
    InputError
        Without ``[uncertainty]`` (and no ``box``), if ``det M_p`` is not proven positive on the
        box, for observer B or an arm that is not two-link.
    """
    box = ParameterBox.of(spec) if box is None else box
    ctx = _context(spec, grid_step_deg)
    enc = w_enclosure(ctx, box)
    if enc is None:
        raise InputError(f"{spec.source}: det M_p is not proven positive on the box "
                         f"{box.lower.tolist()} - {box.upper.tolist()}; expected a box of "
                         "physical plants.")
    ref = plant_gain_system(spec, grid_step_deg=grid_step_deg)
    tvec = ref.scaling
    tb = tvec[::2]
    nrm = lambda X: np.linalg.norm(X, 2, axis=(-2, -1))  # noqa: E731
    K = ctx.grid.size
    rw = enc.rounding
    w = np.array([np.max(nrm(enc.W(i))) for i in range(K)]) + rw
    rn, nmi = ctx.r_n, nrm(ctx.Minv_n)
    nKp, nKd = float(np.max(np.abs(ctx.Kp))), float(np.max(np.abs(ctx.Kd)))
    # X = Mi - Mi W Mi, R = I - Mi W, N = I - W Mi: changes with Mi (r_n) and W (rounding rw)
    mi_hi = nmi + rn
    dX = rn + w * (2 * nmi * rn + rn**2) + mi_hi**2 * rw
    dR = w * rn + mi_hi * rw
    blocks_A = {(1, 0): dR * nKp, (1, 1): dR * nKd}
    blocks_B = {1: dX}
    if ctx.k is not None:
        nK = float(np.max(np.abs(ctx.k)))
        blocks_A.update({(1, 2): dX, (2, 0): nK * rw * nKp, (2, 1): nK * rw * nKd,
                         (2, 2): nK * dR})
        blocks_B[2] = nK * dR
    rA = np.sqrt(sum((v * tb[j] / tb[i]) ** 2 for (i, j), v in blocks_A.items()))
    rB = np.sqrt(sum((v / tb[i]) ** 2 for i, v in blocks_B.items()))
    A_rows, B_rows, ra, rb, grid = [], [], [], [], []
    for i in range(K):
        A, B = _AB_of_W(ctx.Minv_n[i], enc.W(i), ctx.Kp, ctx.Kd, ctx.k)
        A_rows.append(A * tvec[None, None, :] / tvec[None, :, None])
        B_rows.append(B / tvec[None, :, None])
        ra.append(np.full(A.shape[0], rA[i]))
        rb.append(np.full(A.shape[0], rB[i]))
        grid.append(np.full(A.shape[0], ctx.grid[i]))
    M0c, M1c = ctx.M(box.centre)
    return PlantGainSystem(
        A=np.concatenate(A_rows), B=np.concatenate(B_rows), radius_A=np.concatenate(ra),
        radius_B=np.concatenate(rb), grid_rad=np.concatenate(grid), max_gap_rad=ctx.gap,
        scaling=tvec, model=ctx.model, plant=(M0c, M1c), Kp=ctx.Kp, Kd=ctx.Kd,
        observer_gain=ctx.k,
    )


@dataclass(frozen=True, kw_only=True)
class SetGainCertificate:
    """The gain LMI over a parameter box (:func:`certify_set_gain`).

    Attributes
    ----------
    scope : str
        ``"uncertainty set"``.
    certified : bool
        The gain certificate holds (numpy re-check, fixed point) and the direct check at
        sampled plants passed.
    gain : PlantGainCertificate
        Decay rate, mu, P, the input bound W(E) over the set, E and the error bound, for every
        plant of the box (its ``scope`` is ``"uncertainty set"``).
    box : ParameterBox
        The box of masses, inertias and payload.
    n_rows : int
        (grid point, hull vertex) rows of the LMI.
    grid_points : int
        Points of the theta2 grid of [0, pi].
    sampled_max_eig : float
        Largest eigenvalue of the dissipation LMI (without the radii) at the box's vertices and
        :data:`SET_GAIN_SAMPLES` random plants and 361 theta2 values (< 0), a direct check
        that does not use the enclosure; nan when no P was found.
    n_sampled : int
        Matrices of that check.
    elapsed_s : float
        Wall time, s.
    reason : str
        Why not certified (``''`` when certified).
    """

    scope: str
    certified: bool
    gain: PlantGainCertificate = field(repr=False)
    box: ParameterBox = field(repr=False)
    n_rows: int
    grid_points: int
    sampled_max_eig: float
    n_sampled: int
    elapsed_s: float
    reason: str = ""

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields."""
        g = self.gain
        return {
            "scope": self.scope, "certified": self.certified, "reason": self.reason,
            "alpha_per_s": g.alpha, "mu": g.mu, "P": g.P, "scaling": g.scaling,
            "input_scale_Nm": g.input_scale, "input_bound_Nm": g.input_bound,
            "rate_error_bound_rad_s": g.rate_error_bound, "error_bound_rad": g.error_bound,
            "worst_check": g.worst_check, "not_covered": list(g.not_covered),
            "inputs": None if g.inputs is None else g.inputs.as_dict(),
            "box": {"lower": self.box.lower, "upper": self.box.upper},
            "n_rows": self.n_rows, "grid_points": self.grid_points,
            "sampled_max_eig": self.sampled_max_eig, "n_sampled": self.n_sampled,
        }


def certify_set_gain(
    spec: ProblemSpec, dq_ref: np.ndarray, ddq_ref: np.ndarray, *,
    box: ParameterBox | None = None, grid_step_deg: float = SET_GAIN_GRID_STEP_DEG,
    alpha_fractions: tuple[float, ...] = SET_GAIN_ALPHA_FRACTIONS, seed: int = 0,
) -> SetGainCertificate:
    """The gain LMI and the first trial's error bound for every plant of the box.

    :func:`set_gain_system` rows and :func:`set_input_bounds` inputs, solved and re-checked by
    :func:`rcopt.plant_lmi.certify_plant_gain` (one common P), then checked directly at sampled
    plants and configurations.

    Parameters
    ----------
    spec : ProblemSpec
        A planar two-link problem with ``[uncertainty]`` (or ``box``), observer A or none.
    dq_ref, ddq_ref : array_like, shape (2,)
        Peaks of the reference's ``|dq_r|`` and ``|ddq_r|`` per joint.
    box : ParameterBox, optional
        Default :meth:`ParameterBox.of`.
    grid_step_deg : float
        theta2 grid step, degrees.
    alpha_fractions : tuple of float
        Decay rates tried (:func:`rcopt.plant_lmi.certify_plant_gain`).
    seed : int
        Seed of the sampled plants of the direct check.
    """
    t0 = time.perf_counter()
    box = ParameterBox.of(spec) if box is None else box
    system = set_gain_system(spec, box=box, grid_step_deg=grid_step_deg)
    inputs = set_input_bounds(spec, dq_ref, ddq_ref, box=box)
    g = dataclasses.replace(certify_plant_gain(system, inputs, alpha_fractions=alpha_fractions),
                            scope="uncertainty set")
    sampled, n_sampled = math.nan, 0
    reason = g.reason
    if not g.certified:
        reason += (f"; over the set the inputs at zero rate error are W0 = "
                   f"{np.array2string(g.input_scale, precision=4)} N m")
    if g.certified:
        sampled, n_sampled = _sampled_max_eig(spec, box, system, inputs, g, seed)
        if not sampled < 0:
            reason = (f"the direct check at sampled plants found lambda_max = {sampled:.3g} >= 0 "
                      "although the proven bound holds: a defect")
    ok = g.certified and sampled < 0
    return SetGainCertificate(
        scope="uncertainty set", certified=ok, gain=g, box=box, n_rows=int(system.A.shape[0]),
        grid_points=int(np.unique(system.grid_rad).size), sampled_max_eig=sampled,
        n_sampled=n_sampled, elapsed_s=time.perf_counter() - t0, reason="" if ok else reason)


def _sampled_max_eig(spec: ProblemSpec, box: ParameterBox, system: PlantGainSystem,
                     inputs: PlantInputBounds, g: PlantGainCertificate,
                     seed: int) -> tuple[float, int]:
    """The dissipation LMI at sampled plants and dense theta2, with the certificate's scaling."""
    ctx = _context(spec, 2.0)  # only its model and M(p) are used
    rng = np.random.default_rng(seed)
    width = box.upper - box.lower
    plants = np.concatenate([box.vertices(),
                             box.lower + rng.random((SET_GAIN_SAMPLES, 5)) * width])
    W0 = np.maximum(inputs.bound(0.0), 1e-9)
    cB = float(np.max(np.linalg.norm(system.B * W0[None, None, :], 2, axis=(1, 2))))
    T = system.scaling
    P, mu, alpha = g.P, g.mu, g.alpha
    nx = P.shape[0]
    worst, n = -math.inf, 0
    for th in np.linspace(0.0, math.pi, 361):
        c = math.cos(th)
        Mn = ctx.model[0] + c * ctx.model[1]
        M0, M1 = ctx.M(plants)
        for j in range(plants.shape[0]):
            A, B = _AB_gain(Mn, M0[j] + c * M1[j], ctx.Kp, ctx.Kd, ctx.k)
            A = A * T[None, :] / T[:, None]
            B = (B / T[:, None]) * W0[None, :] / cB
            L = np.zeros((nx + 2, nx + 2))
            L[:nx, :nx] = A.T @ P + P @ A + 2 * alpha * P
            L[:nx, nx:] = P @ B
            L[nx:, :nx] = B.T @ P
            L[nx:, nx:] = -mu * np.eye(2)
            worst = max(worst, float(np.linalg.eigvalsh(0.5 * (L + L.T))[-1]))
            n += 1
    return worst, n
