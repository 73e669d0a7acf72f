r"""Decay-rate certificate of the mismatched error system over the uncertainty set.

:mod:`rcopt.plant_lmi` proves the decay-rate LMI for the plant of the file. Over
``[uncertainty]`` (link masses, centroidal inertias and a tip payload in a box, the ``[plant]``
geometry; :class:`rcopt.problem.UncertaintySpec`) the error matrix :math:`A(\theta_2, p)` is not
multi-affine in the plant parameters p (it contains :math:`M_p^{-1}`), so its vertices do not
suffice. This module encloses, on every cell :math:`|\theta - \theta_k| \le g` of the theta2
grid of ``[0, pi]`` and every sub-box of parameters, the one matrix through which A depends on
the plant in a polytope whose vertices are computed exactly (:func:`w_enclosure`), and proves
the LMI at those vertices (:func:`certify_set_decay`, docs/plant-certificate.md "Decay rate
over the uncertainty set").

**The variable.** With observer A the error matrix depends on the plant only through
:math:`W = M_n - M_n M_p^{-1} M_n` (:math:`= N\,\Delta M`), and affinely: its blocks are
``-W Kd Kp``, ``W (Kp - Kd^2)``, ``-K + W M_n^-1 K + W Kd M_n^-1`` beside ``M_n^-1``
(without observer ``R = I - M_n^-1 W``; :func:`error_matrix_of_W`). W is small where the plant
is close to the model, and its change along a cell is small too (M_n and M_p change together).

**The enclosure.** ``M_p(c, p) = M0(p) + M1(p) c`` (``c = cos theta2``), ``M0``, ``M1``
affine in p; on a cell, c lies in ``[c_lo, c_hi]`` (exact: cos is monotone on ``[0, pi]``).
For a 2 x 2 matrix ``adj`` is linear and ``M adj(M) = det(M) I``, so
``W = Num / det(M_p)`` with ``Num = det(M_p) M_n - M_n adj(M_p) M_n``: Num and ``det M_p``
are polynomials in ``(c, p)`` (degree 3 in c, at most 2 in each p_i). In the tensor Bernstein
basis of the cell x sub-box (``beta_j >= 0``, ``sum beta_j = 1``),
``(Num, det) = sum_j beta_j (N_j, d_j)``; when every ``d_j > 0``,
``W = sum_j lambda_j N_j / d_j`` with ``lambda_j = beta_j d_j / sum_k beta_k d_k``, a convex
combination. So W lies in the convex hull of the points ``N_j / d_j`` (qhull's vertices, in the
three entries of the symmetric W). There is no series and no remainder: only the rounding of
the Bernstein transform (a ball of about 1e-9) and the change of ``M_n^-1`` over the cell at
fixed W (the model's cover of :mod:`rcopt.plant_lmi`) remain as the between-grid radius, and
neither grows with the box.

The LMI ``A^T P + P A + 2 alpha P`` is affine in W for fixed ``M_n^-1``, so it holds on the hull
if it holds at its vertices; the radius enters as the term ``2 t r I`` of
:func:`rcopt.plant_lmi.certify_plant_decay`, which solves the stacked (sub-box, cell, hull
vertex) constraints. All sub-boxes use the block scaling of the plant of the file, so one
common P is meaningful; if none exists, each sub-box gets its own P (the plant parameters do
not change in time, so a P per sub-box certifies each plant).

Scope: every plant of the box of ``[uncertainty]`` masses, inertias and payload (the other
ranges of the sampled study, friction, disturbance, base, centres of mass, noise, do not enter
A), observer A or none, the configuration frozen as in :mod:`rcopt.plant_lmi`.

Examples
--------
The rows of the box of painting_sweep.toml: 91 cells of a 2-degree grid, each with the
vertices of its polytope of W:

>>> from rcopt.problem import load_problem, problems_dir
>>> from rcopt.set_lmi import ParameterBox, sub_box_error_system
>>> spec = load_problem(problems_dir() / "painting_sweep.toml")
>>> ParameterBox.of(spec).vertices().shape
(32, 5)
>>> rows = sub_box_error_system(spec, ParameterBox.of(spec))
>>> rows.A.shape[1:], int(rows.A.shape[0]) > 91, bool(rows.radius.max() < 1)
((6, 6), True, True)
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from rcopt.errors import InputError
from rcopt.plant_ilc import inertia_matrices
from rcopt.plant_lmi import (
    _A,
    PlantDecayCertificate,
    PlantErrorSystem,
    _plant_grid,
    certify_plant_decay,
    plant_error_system,
)

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.problem import ProblemSpec

__all__ = [
    "PARAMETER_NAMES",
    "ParameterBox",
    "SubBoxDecay",
    "SetDecayCertificate",
    "WEnclosure",
    "error_matrix_of_W",
    "w_enclosure",
    "sub_box_error_system",
    "certify_set_decay",
    "SET_DECAY_MAX_BOXES",
    "SET_DECAY_SDP_MARGIN",
]

#: The plant parameters of a box, in order (kg, kg, kg m^2, kg m^2, kg).
PARAMETER_NAMES = ("mass_1_kg", "mass_2_kg", "inertia_1_kg_m2", "inertia_2_kg_m2", "payload_kg")

#: Default cap on the number of sub-boxes of :func:`certify_set_decay`.
SET_DECAY_MAX_BOXES = 32

#: The SDP's margin ``-(A^T P + P A + 2 alpha P + 2 t r I) >= margin I`` over the set: with
#: thousands of LMI blocks Clarabel's "optimal" P can miss the default 1e-7 by a few 1e-7 in
#: the numpy re-check (measured: 6.5e-7 on painting_sweep's box), so the set asks for more
#: room; the re-check decides either way.
SET_DECAY_SDP_MARGIN = 1e-5

#: Plants sampled per sub-box (besides its vertices) for the direct check of the accepted P.
SET_DECAY_SAMPLES = 40


@dataclass(frozen=True, kw_only=True, eq=False)
class ParameterBox:
    """A box of plant parameters ``p = (m1, m2, I1, I2, m_L)`` (:data:`PARAMETER_NAMES`).

    Attributes
    ----------
    lower, upper : numpy.ndarray, shape (5,)
        Bounds of the link masses (kg), centroidal inertias (kg m^2) and tip payload (kg).
    """

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if lo.shape != (5,) or hi.shape != (5,) or not np.all(lo <= hi):
            raise InputError(f"ParameterBox: lower = {lo.tolist()}, upper = {hi.tolist()}; "
                             "expected 5 values each (m1, m2, I1, I2, payload) with "
                             "lower <= upper.")
        if not (np.all(lo[:4] > 0) and lo[4] >= 0):
            raise InputError(f"ParameterBox: lower = {lo.tolist()}; expected positive masses "
                             "and inertias and a payload >= 0.")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    @property
    def centre(self) -> np.ndarray:
        """The centre of the box."""
        return 0.5 * (self.lower + self.upper)

    def vertices(self) -> np.ndarray:
        """The box's vertices, shape (n_vertices, 5) (an axis of zero width counted once)."""
        axes = [sorted({float(a), float(b)}) for a, b in zip(self.lower, self.upper, strict=True)]
        return np.array(list(itertools.product(*axes)))

    def halves(self, axis: int) -> tuple[ParameterBox, ParameterBox]:
        """The two halves of the box along ``axis``."""
        mid = 0.5 * (self.lower[axis] + self.upper[axis])
        hi1, lo2 = self.upper.copy(), self.lower.copy()
        hi1[axis] = lo2[axis] = mid
        return ParameterBox(lower=self.lower, upper=hi1), ParameterBox(lower=lo2, upper=self.upper)

    @classmethod
    def of(cls, spec: ProblemSpec) -> ParameterBox:
        """The box of ``[uncertainty]``: ``s_i [robot].masses_i``, ``t_i [robot].inertias_i``,
        the payload range (as :func:`rcopt.plant_ilc.uncertainty_vertices`)."""
        u = spec.uncertainty
        if u is None:
            raise InputError(f"{spec.source}: no [uncertainty] section; expected one for the "
                             "decay LMI over the set (docs/problem-format.md).")
        rm, ri = np.asarray(spec.robot.masses, float), np.asarray(spec.robot.inertias, float)
        lo = np.concatenate([np.asarray(u.mass_scale_min) * rm,
                             np.asarray(u.inertia_scale_min) * ri, [u.payload_min_kg]])
        hi = np.concatenate([np.asarray(u.mass_scale_max) * rm,
                             np.asarray(u.inertia_scale_max) * ri, [u.payload_max_kg]])
        return cls(lower=lo, upper=hi)

    @classmethod
    def around(cls, spec: ProblemSpec, relative: float, *, payload_max_kg: float = 0.0
               ) -> ParameterBox:
        """``[plant]`` masses and inertias times ``[1 - relative, 1 + relative]``, payload
        ``[0, payload_max_kg]`` (for studies of how wide a box can be certified)."""
        t = spec.plant.resolved(spec.robot)
        p = np.concatenate([np.asarray(t["masses"], float), np.asarray(t["inertias"], float)])
        return cls(lower=np.concatenate([p * (1 - relative), [0.0]]),
                   upper=np.concatenate([p * (1 + relative), [payload_max_kg]]))


@dataclass(frozen=True)
class _Context:
    """What every sub-box shares: the grid, the model on it, the affine map p -> (M0, M1)."""

    Kp: np.ndarray
    Kd: np.ndarray
    k: np.ndarray | None
    model: tuple[np.ndarray, np.ndarray]
    grid: np.ndarray
    gap: float
    c: np.ndarray  # (K,) cos theta_k
    c_ends: np.ndarray  # (K, 2): exact range of cos theta over each cell
    Mn: np.ndarray
    Minv_n: np.ndarray
    r_n: np.ndarray
    base: tuple[np.ndarray, np.ndarray]  # M0, M1 at p = 0
    slope: tuple[np.ndarray, np.ndarray]  # (5, 2, 2) each: dM0/dp_i, dM1/dp_i
    block_scaling: np.ndarray

    def M(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(M0, M1)`` of plants p, shape (..., 5) -> (..., 2, 2) each."""
        p = np.asarray(p, float)
        return (self.base[0] + np.einsum("...i,ijk->...jk", p, self.slope[0]),
                self.base[1] + np.einsum("...i,ijk->...jk", p, self.slope[1]))


def _context(spec: ProblemSpec, grid_step_deg: float) -> _Context:
    model, _, Kp, Kd, k, grid, gap, _, Mn, _ = _plant_grid(spec, grid_step_deg)
    t = spec.plant.resolved(spec.robot)

    def M_of(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return inertia_matrices(p[:2], t["lengths"], t["com"], p[2:4], p[4])

    base = M_of(np.zeros(5))
    eye = np.eye(5)
    slope = tuple(np.array([M_of(eye[i])[j] - base[j] for i in range(5)]) for j in range(2))
    c = np.cos(grid)
    c_ends = np.stack([np.cos(np.minimum(grid + gap, math.pi)),
                       np.cos(np.maximum(grid - gap, 0.0))], axis=1)
    # the model's inverse: dM_n = (c - c_k) M1_n, affine in c, so its extremes are at the ends
    Minv_n = np.linalg.inv(Mn)
    dMn = (c_ends - c[:, None])[:, :, None, None] * model[1][None, None]
    nrm = lambda X: np.linalg.norm(X, 2, axis=(-2, -1))  # noqa: E731
    a = np.max(nrm(Minv_n[:, None] @ dMn @ Minv_n[:, None]), axis=1)
    b = np.max(nrm(dMn @ Minv_n[:, None]), axis=1)
    if not np.all(b < 1.0):
        raise InputError(f"grid_step_deg = {grid_step_deg} is too coarse for the between-grid "
                         "bound of M_n^-1; expected finer.")
    tb = plant_error_system(spec, grid_step_deg=grid_step_deg).scaling[::2]
    return _Context(Kp=Kp, Kd=Kd, k=k, model=model, grid=grid, gap=gap, c=c, c_ends=c_ends,
                    Mn=Mn, Minv_n=Minv_n, r_n=a / (1.0 - b), base=base,
                    slope=slope, block_scaling=tb)


@dataclass(frozen=True, eq=False)
class _BoxRows:
    box: ParameterBox
    A: np.ndarray  # (rows, nx, nx), scaled: A(theta_k, X_v) at the vertices of the X-polytope
    radius: np.ndarray  # (rows,): the bound of the rest; inf where det M_p is not proven > 0
    cell: np.ndarray  # (rows,): the grid point of each row
    split_axis: int
    screened: bool  # a proven enclosure (else the rows are the centre's, not a proof)
    enclosure: WEnclosure | None = None

    @property
    def bounded(self) -> bool:
        return bool(np.all(np.isfinite(self.radius)))

    @property
    def hopeless(self) -> bool:
        """A row's radius exceeds ``-lambda_min(sym A)``: no P satisfies its LMI.

        For ``I <= P <= t I`` and x the unit eigenvector of P's largest eigenvalue,
        ``x^T (A^T P + P A) x + 2 r t >= 2 ||P|| lambda_min(sym A) + 2 r t``, which is
        negative only if ``r < -lambda_min(sym A)`` (as ``||P|| <= t``).
        """
        sym = 0.5 * (self.A + np.transpose(self.A, (0, 2, 1)))
        return bool(np.any(self.radius >= -np.linalg.eigvalsh(sym)[:, 0]))


def _hull_points(points: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of points (n, 3) (all distinct points if degenerate)."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.unique(points, axis=0)
    if pts.shape[0] <= 4:
        return pts
    try:
        return pts[ConvexHull(pts).vertices]
    except QhullError:  # flat or collinear: every point is kept
        return pts


def _bernstein_inverse(n: int) -> np.ndarray:
    """``B^-1`` with ``B[k, j] = C(n, j) t_k^j (1 - t_k)^(n - j)``, ``t_k = k / n``: maps the
    values of a polynomial of degree <= n at the nodes ``t_k`` to its Bernstein coefficients."""
    if n == 0:
        return np.ones((1, 1))
    t = np.arange(n + 1) / n
    j = np.arange(n + 1)
    B = (np.array([math.comb(n, i) for i in j])[None, :] * t[:, None] ** j[None, :]
         * (1.0 - t[:, None]) ** (n - j)[None, :])
    return np.linalg.inv(B)


def _p_degrees(ctx: _Context, box: ParameterBox) -> tuple[int, ...]:
    """Degree of ``det M_p`` (and of the numerator of W) in each plant parameter.

    ``M_p = [[a + 2 beta c, b + beta c], [b + beta c, b]]`` with (a, b, beta) affine in p
    (:func:`rcopt.plant_ilc.inertia_matrices`), so ``det M_p = b (a - b) - beta^2 c^2``; its
    coefficient of ``p_i^2`` is ``b_i (a_i - b_i) - beta_i^2 c^2`` (``a_i, b_i, beta_i`` the
    slopes). Where that is exactly zero the degree is 1 (masses and inertias of link 1, the
    inertia of link 2), else 2; a parameter of zero width has degree 0.
    """
    s0, s1 = ctx.slope
    deg = []
    for i in range(5):
        if box.upper[i] == box.lower[i]:
            deg.append(0)
            continue
        a, b, beta = s0[i][0, 0], s0[i][1, 1], s1[i][0, 1]
        structured = (s0[i][0, 1] == b and s1[i][0, 0] == 2 * beta and s1[i][1, 1] == 0.0
                      and s1[i][1, 0] == beta)
        deg.append(1 if structured and b * (a - b) == 0.0 and beta == 0.0 else 2)
    return tuple(deg)


def error_matrix_of_W(Minv_n: np.ndarray, W: np.ndarray, Kp: np.ndarray, Kd: np.ndarray,
          k: np.ndarray | None) -> np.ndarray:
    """The error matrix as a function of ``W = M_n - M_n M_p^-1 M_n`` and ``M_n^-1`` (batched).

    Observer A: ``[[0, I, 0], [-Kp, -Kd, M_n^-1], [-W Kd Kp, W (Kp - Kd^2), -K + W M_n^-1 K
    + W Kd M_n^-1]]``; no observer: ``[[0, I], [-R Kp, -R Kd]]``, ``R = I - M_n^-1 W``. Equal
    to :func:`rcopt.plant_lmi._A` at the plant whose W it is (tests/test_set_lmi.py).
    """
    n = W.shape[-1]
    Kp_, Kd_ = np.diag(Kp), np.diag(Kd)
    Minv_n = np.broadcast_to(Minv_n, W.shape)
    if k is None:
        R = np.eye(n) - Minv_n @ W
        A = np.zeros(W.shape[:-2] + (2 * n, 2 * n))
        A[..., :n, n:] = np.eye(n)
        A[..., n:, :n] = -R @ Kp_
        A[..., n:, n:] = -R @ Kd_
        return A
    A = np.zeros(W.shape[:-2] + (3 * n, 3 * n))
    A[..., :n, n : 2 * n] = np.eye(n)
    A[..., n : 2 * n, :n] = -Kp_
    A[..., n : 2 * n, n : 2 * n] = -Kd_
    A[..., n : 2 * n, 2 * n :] = Minv_n
    A[..., 2 * n :, :n] = -W @ Kd_ @ Kp_
    A[..., 2 * n :, n : 2 * n] = W @ (Kp_ - Kd_ @ Kd_)
    A[..., 2 * n :, 2 * n :] = -np.diag(k) + W @ Minv_n @ np.diag(k) + W @ Kd_ @ Minv_n
    return A


@dataclass(frozen=True, eq=False)
class WEnclosure:
    """The proven polytope of ``W(theta2, p)`` over every cell of the grid and a parameter box.

    Attributes
    ----------
    points : list of numpy.ndarray, shape (n_i, 3)
        Per grid cell: the hull vertices, entries ``(W11, W12, W22)`` (W is symmetric); every
        ``W(c, p)`` with c in the cell's exact range of ``cos theta2`` and p in the box lies in
        their convex hull, up to ``rounding``.
    det_range : numpy.ndarray, shape (K, 2)
        Proven bounds of ``det M_p`` per cell (the smallest and largest Bernstein coefficient).
    rounding : numpy.ndarray, shape (K,)
        Bound of the floating-point error of the points (2-norm of W), a ball added to the hull.
    degrees : tuple of int
        Bernstein degrees in ``(c, m1, m2, I1, I2, m_L)``.
    """

    points: list[np.ndarray]
    det_range: np.ndarray
    rounding: np.ndarray
    degrees: tuple[int, ...]

    def W(self, i: int) -> np.ndarray:
        """The hull vertices of cell i as symmetric matrices, shape (n_i, 2, 2)."""
        h = self.points[i]
        W = np.empty((h.shape[0], 2, 2))
        W[:, 0, 0], W[:, 0, 1], W[:, 1, 0], W[:, 1, 1] = h[:, 0], h[:, 1], h[:, 1], h[:, 2]
        return W


def _bernstein_coefficients(ctx: _Context, box: ParameterBox
                            ) -> tuple[np.ndarray, np.ndarray, tuple[int, ...], float]:
    """Tensor Bernstein coefficients of ``(Num11, Num12, Num22, det M_p)`` on every cell x box.

    Returns the coefficients, shape (K, 4, d_1 + 1, ..., d_5 + 1, 4) (axis 1: c), the largest
    magnitude of the terms of each component at the nodes, shape (K, 4) (for the rounding
    bound), the degrees ``(3, d_1, ..., d_5)`` and the growth factor ``prod ||B^-1||_inf`` of
    the transform.
    """
    dp = _p_degrees(ctx, box)
    degrees = (3,) + dp
    K = ctx.grid.size
    # nodes per parameter axis, and the plants on the tensor grid
    axes = [box.lower[i] + (np.arange(dp[i] + 1) / max(dp[i], 1)) * (box.upper[i] - box.lower[i])
            for i in range(5)]
    P = np.array(list(itertools.product(*axes)))  # (np_, 5)
    M0, M1 = ctx.M(P)  # (np_, 2, 2)
    t = np.arange(4) / 3.0
    c = ctx.c_ends[:, 0, None] + t[None, :] * (ctx.c_ends[:, 1] - ctx.c_ends[:, 0])[:, None]
    cc = c[:, :, None, None, None]  # (K, 4, 1, 1, 1)
    Mp = M0[None, None] + cc * M1[None, None]  # (K, 4, np_, 2, 2)
    Mn = (ctx.model[0][None, None] + c[:, :, None, None] * ctx.model[1][None, None])[:, :, None]
    det = Mp[..., 0, 0] * Mp[..., 1, 1] - Mp[..., 0, 1] * Mp[..., 1, 0]
    adj = np.empty_like(Mp)
    adj[..., 0, 0], adj[..., 1, 1] = Mp[..., 1, 1], Mp[..., 0, 0]
    adj[..., 0, 1], adj[..., 1, 0] = -Mp[..., 0, 1], -Mp[..., 1, 0]
    num = det[..., None, None] * Mn - Mn @ adj @ Mn
    vals = np.stack([num[..., 0, 0], num[..., 0, 1], num[..., 1, 1], det], axis=-1)
    vals = vals.reshape((K, 4) + tuple(d + 1 for d in dp) + (4,))
    # magnitudes of the terms (before the cancellation in Num), for the rounding bound
    aMn = np.abs(Mn)
    mag_num = np.abs(det)[..., None, None] * aMn + aMn @ np.abs(adj) @ aMn
    mag = np.stack([mag_num[..., 0, 0], mag_num[..., 0, 1], mag_num[..., 1, 1],
                    np.abs(Mp[..., 0, 0] * Mp[..., 1, 1]) + Mp[..., 0, 1] ** 2], axis=-1)
    # values at the nodes -> tensor Bernstein coefficients, one axis at a time
    coef = vals
    growth = 1.0
    for ax, n in enumerate(degrees):
        Binv = _bernstein_inverse(n)
        growth *= float(np.max(np.sum(np.abs(Binv), axis=1)))
        coef = np.moveaxis(np.tensordot(coef, Binv, axes=([ax + 1], [1])), -1, ax + 1)
    return coef, np.max(mag.reshape(K, -1, 4), axis=1), degrees, growth


def w_enclosure(ctx: _Context, box: ParameterBox) -> WEnclosure | None:
    r"""Per cell, a polytope that contains ``W(c, p)`` for every c of the cell, p of the box.

    ``W = M_n - M_n M_p^-1 M_n = Num / det M_p`` with ``Num = det(M_p) M_n - M_n adj(M_p) M_n``
    (``adj`` of a 2 x 2 is linear, ``M_p adj M_p = det M_p I``). Both Num and ``det M_p`` are
    polynomials in ``(c, p)`` of degree 3 in c and :func:`_p_degrees` in each p_i, so with the
    tensor Bernstein basis ``beta_j >= 0``, ``sum beta_j = 1`` on the cell x box:
    ``(Num, det) = sum_j beta_j (N_j, d_j)`` (the coefficients, exact interpolation at the
    tensor nodes). If every ``d_j > 0`` then ``W = sum_j lambda_j N_j / d_j`` with
    ``lambda_j = beta_j d_j / sum_k beta_k d_k``, a convex combination: W lies in the convex
    hull of the points ``N_j / d_j``. No Neumann series, no remainder: the enclosure is exact
    at the box's vertices and loose only by the Bernstein form's O(width^2) gap.

    Returns None if some ``d_j <= 0`` (the sub-box must be split).
    """
    coef, big, degrees, growth = _bernstein_coefficients(ctx, box)
    K = ctx.grid.size
    coef = coef.reshape(K, -1, 4)
    d = coef[..., 3]
    # floating point: a node value is off by a few eps times the magnitude of its terms, and
    # each coefficient is a sum of at most prod(n + 1) products of node values and B^-1's
    # entries (at most growth times the largest in absolute sum)
    eps = np.finfo(float).eps
    n_terms = float(np.prod([n + 1 for n in degrees]))
    err = 4 * (n_terms + 16) * eps * growth * big  # (K, 4): absolute, per component
    d_lo = np.min(d, axis=1) - err[:, 3]
    if not np.all(d_lo > 0):
        return None
    pts = coef[..., :3] / d[..., None]
    # |N/d - N'/d'| <= |N - N'| / d' + |N| |d - d'| / (d d'); a symmetric 2x2 with entries at
    # most e has norm at most 2 e
    nmax = np.max(np.abs(coef[..., :3]), axis=(1, 2))
    rounding = 2.0 * (np.max(err[:, :3], axis=1) / d_lo + nmax * err[:, 3] / d_lo**2)
    rounding = rounding + 8 * eps * np.max(np.abs(pts), axis=(1, 2))
    points = [_hull_points(pts[i]) for i in range(K)]
    return WEnclosure(points=points, det_range=np.stack([d_lo, np.max(d, axis=1)], axis=1),
                      rounding=rounding, degrees=degrees)


def _box_rows(ctx: _Context, box: ParameterBox) -> _BoxRows:
    """The rows of the decay LMI of one sub-box (:func:`sub_box_error_system`)."""
    nrm = lambda X: np.linalg.norm(X, 2, axis=(-2, -1))  # noqa: E731
    K = ctx.grid.size
    tb = ctx.block_scaling
    tvec = np.repeat(tb, 2)
    # the axis along which the box's half-width moves W most (dW = M_n X E_i X M_n at the centre)
    M0c, M1c = ctx.M(box.centre)
    X = np.linalg.inv(M0c[None] + ctx.c[:, None, None] * M1c[None])
    E = ctx.slope[0][:, None] + ctx.c[None, :, None, None] * ctx.slope[1][:, None]  # (5, K, 2, 2)
    share = 0.5 * (box.upper - box.lower) * np.max(
        nrm(ctx.Mn[None] @ X[None] @ E @ X[None] @ ctx.Mn[None]), axis=1)
    split_axis = int(np.argmax(share))
    enc = w_enclosure(ctx, box)
    Wc = ctx.Mn - ctx.Mn @ X @ ctx.Mn
    Ac = error_matrix_of_W(ctx.Minv_n, Wc, ctx.Kp, ctx.Kd, ctx.k)
    Ac = Ac * tvec[None, None, :] / tvec[None, :, None]
    if enc is None:  # det M_p not proven positive: the centre rows only, never solved
        return _BoxRows(box=box, A=Ac, radius=np.full(K, np.inf), cell=np.arange(K),
                        split_axis=split_axis, screened=False, enclosure=None)
    # the rest: the change of M_n^-1 over the cell at fixed W (bound r_n of the model's cover),
    # and the rounding ball of the enclosure through A's linear part in W
    rw = enc.rounding
    w = np.array([np.max(nrm(enc.W(i))) for i in range(K)]) + rw  # sup ||W|| (convex)
    Kp_, Kd_ = np.diag(ctx.Kp), np.diag(ctx.Kd)
    nKp, nKd = np.linalg.norm(Kp_, 2), np.linalg.norm(Kd_, 2)
    rn, nmi = ctx.r_n, nrm(ctx.Minv_n)
    if ctx.k is None:
        dR = nmi * rw + rn * w + rn * rw  # R = I - M_n^-1 W
        blocks = {(1, 0): dR * nKp, (1, 1): dR * nKd}
    else:
        kk = float(np.max(np.abs(ctx.k)))
        blocks = {
            (1, 2): rn,
            (2, 0): rw * np.linalg.norm(Kd_ @ Kp_, 2),
            (2, 1): rw * np.linalg.norm(Kp_ - Kd_ @ Kd_, 2),
            (2, 2): (rw * nmi + w * rn + rw * rn) * (kk + nKd),
        }
    r = np.sqrt(sum((v * tb[jj] / tb[ii]) ** 2 for (ii, jj), v in blocks.items()))
    A_rows, r_rows, cells = [], [], []
    for i in range(K):
        A = error_matrix_of_W(ctx.Minv_n[i], enc.W(i), ctx.Kp, ctx.Kd, ctx.k)
        A_rows.append(A * tvec[None, None, :] / tvec[None, :, None])
        r_rows.append(np.full(A.shape[0], r[i]))
        cells.append(np.full(A.shape[0], i))
    return _BoxRows(box=box, A=np.concatenate(A_rows), radius=np.concatenate(r_rows),
                    cell=np.concatenate(cells), split_axis=split_axis, screened=True,
                    enclosure=enc)


def sub_box_error_system(
    spec: ProblemSpec, box: ParameterBox, *, grid_step_deg: float = 2.0
) -> PlantErrorSystem:
    r"""The decay LMI's constraints of one sub-box, as a stacked error system.

    Each row ``A[j]`` is the error matrix at a grid point ``grid_rad[j]`` with W at a vertex of
    the hull that covers the cell and the sub-box (module docstring), in the block scaling of
    the plant of the file; ``radius[j]`` is the proven bound of the rest. If the LMI holds at
    every row with its radius, it holds for every theta2 and every plant of the sub-box.
    Where ``det M_p`` is not proven positive on the sub-box the rows are the centre plant's
    with ``radius = inf`` (they prove nothing and :func:`certify_set_decay` halves such a
    sub-box).

    Raises
    ------
    InputError
        As :func:`rcopt.plant_lmi.plant_error_system` (observer B, not two links).
    """
    ctx = _context(spec, grid_step_deg)
    rows = _box_rows(ctx, box)
    return _as_system(ctx, [rows])


def _as_system(ctx: _Context, rows: list[_BoxRows]) -> PlantErrorSystem:
    """The stacked (sub-box, grid point) constraints as one system for certify_plant_decay."""
    centre = ctx.M(rows[0].box.centre)
    return PlantErrorSystem(
        Kp=ctx.Kp, Kd=ctx.Kd, observer_gain=ctx.k, model=ctx.model, plant=centre,
        grid_rad=np.concatenate([ctx.grid[r.cell] for r in rows]), max_gap_rad=ctx.gap,
        A=np.concatenate([r.A for r in rows]), radius=np.concatenate([r.radius for r in rows]),
        scaling=np.repeat(ctx.block_scaling, 2),
    )


@dataclass(frozen=True, kw_only=True)
class SubBoxDecay:
    """One sub-box of a set certificate and its decay certificate.

    Attributes
    ----------
    box : ParameterBox
        The sub-box.
    alpha : float
        Decay rate proven for every plant of the sub-box, 1/s (0 if not certified).
    certified : bool
        Its own P (or the common P) passed the numpy re-check.
    P : numpy.ndarray or None
        Its own P (None when the common P covers it).
    max_radius : float
        Largest between-grid radius of its rows (scaled): the change of ``M_n^-1`` over a
        cell at fixed W and the polytope's rounding ball.
    """

    box: ParameterBox
    alpha: float
    certified: bool
    P: np.ndarray | None = field(repr=False)
    max_radius: float


@dataclass(frozen=True, kw_only=True)
class SetDecayCertificate:
    r"""A decay rate certified for every plant of a parameter box (:func:`certify_set_decay`).

    ``V = x'^T P x'`` (``x' = T^-1 x``, ``T = diag(scaling)``) satisfies
    :math:`\dot V \le -2\alpha V` for every theta2(t) and every plant of the box (with
    ``common_P``), or of the sub-box whose P it is.

    Attributes
    ----------
    scope : str
        ``"uncertainty set"``.
    certified : bool
        Every sub-box proven and every P re-checked in numpy.
    alpha : float
        Decay rate proven over the whole box, 1/s (the smallest over sub-boxes without a
        common P); 0 if not certified.
    common_P : bool
        One P for every sub-box (else one P per sub-box).
    P : numpy.ndarray or None
        The common P.
    box : ParameterBox
        The whole box.
    sub_boxes : tuple of SubBoxDecay
        The partition.
    max_boxes : int
        The cap on the number of sub-boxes.
    abscissa : float
        Largest real part of the eigenvalues over the rows (at the vertices of the polytopes
        of W on every cell), 1/s.
    worst_check : float
        Largest proven ``lambda_max(...) + 2 ||P|| r`` over every (sub-box, grid point), < 0.
    sampled_max_eig : float
        Largest ``lambda_max(A^T P + P A + 2 alpha P)`` at sampled plants (the vertices and
        :data:`SET_DECAY_SAMPLES` random plants of every sub-box) and 1441 theta2 values, a
        direct check that does not use the bound (< 0).
    n_sampled : int
        Matrices of the sampled check.
    grid_points : int
        Points of the theta2 grid of [0, pi].
    scaling : numpy.ndarray
        The diagonal of T.
    n_solves : int
        LMI solves.
    elapsed_s : float
        Wall time, s.
    reason : str
        Why it is not certified (``''`` when it is).
    """

    scope: str
    certified: bool
    alpha: float
    common_P: bool
    P: np.ndarray | None = field(repr=False)
    box: ParameterBox
    sub_boxes: tuple[SubBoxDecay, ...] = field(repr=False)
    max_boxes: int
    abscissa: float
    worst_check: float
    sampled_max_eig: float
    n_sampled: int
    grid_points: int
    scaling: np.ndarray = field(repr=False)
    n_solves: int
    elapsed_s: float
    reason: str = ""

    @property
    def n_boxes(self) -> int:
        """Number of sub-boxes."""
        return len(self.sub_boxes)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields (arrays as lists)."""
        return {
            "scope": self.scope, "certified": self.certified, "reason": self.reason,
            "alpha_per_s": self.alpha, "common_P": self.common_P, "P": self.P,
            "coordinates": (
                "P is for x' = T^-1 x, T = diag(scaling), x = [e; edot; tau_tilde] (e = q - q_r) "
                "or [e; edot] without observer"),
            "scaling": self.scaling, "parameters": list(PARAMETER_NAMES),
            "box": {"lower": self.box.lower, "upper": self.box.upper},
            "n_boxes": self.n_boxes, "max_boxes": self.max_boxes,
            "sub_boxes": [{"lower": s.box.lower, "upper": s.box.upper, "alpha_per_s": s.alpha,
                           "certified": s.certified, "P": s.P, "max_radius": s.max_radius}
                          for s in self.sub_boxes],
            "abscissa_per_s": self.abscissa, "worst_check": self.worst_check,
            "sampled_max_eig": self.sampled_max_eig, "n_sampled": self.n_sampled,
            "grid_points": self.grid_points, "n_solves": self.n_solves,
        }


def _sampled_max_eig(ctx: _Context, box: ParameterBox, P: np.ndarray, alpha: float,
                     rng: np.random.Generator) -> tuple[float, int]:
    """Largest eigenvalue of the decay LMI at the box's vertices and random plants, dense theta2."""
    T = np.repeat(ctx.block_scaling, 2)
    theta = np.linspace(0.0, math.pi, 1441)
    plants = np.concatenate([box.vertices(),
                             box.lower + rng.random((SET_DECAY_SAMPLES, 5))
                             * (box.upper - box.lower)])
    M0, M1 = ctx.M(plants)
    c = np.cos(theta)[None, :, None, None]
    Mn = (ctx.model[0] + c * ctx.model[1])[0]
    worst = -math.inf
    for j in range(plants.shape[0]):
        A = _A(Mn, M0[j] + c[0] * M1[j], ctx.Kp, ctx.Kd, ctx.k)
        A = A * T[None, None, :] / T[None, :, None]
        L = np.transpose(A, (0, 2, 1)) @ P + P @ A + 2.0 * alpha * P
        L = 0.5 * (L + np.transpose(L, (0, 2, 1)))
        worst = max(worst, float(np.max(np.linalg.eigvalsh(L)[:, -1])))
    return worst, plants.shape[0] * theta.size


def certify_set_decay(
    spec: ProblemSpec,
    *,
    box: ParameterBox | None = None,
    grid_step_deg: float = 2.0,
    max_boxes: int = SET_DECAY_MAX_BOXES,
    tolerance: float = 0.25,
    seed: int = 0,
) -> SetDecayCertificate:
    """Decay rate of the mismatched error system, proven for every plant of a parameter box.

    1. Halve the box (along the axis whose half-width moves W most) until every sub-box has
       ``det M_p`` proven positive (:func:`w_enclosure`) and no row whose radius exceeds
       ``-lambda_min(sym A)`` (no P could satisfy it) (:func:`sub_box_error_system`).
    2. Solve one SDP with a common P over every (sub-box, grid point, hull vertex)
       (:func:`rcopt.plant_lmi.certify_plant_decay`: bisection on alpha, numpy re-check).
    3. If that fails, prove each sub-box with its own P; halve those that fail and repeat,
       then try a common P once more. A sub-box whose centre plant alone (no radius in p) has
       no P is reported: no partition can certify it on this grid.

    More than ``max_boxes`` sub-boxes gives "not certified: needed more than K sub-boxes".
    Every accepted P is also checked directly at sampled plants and configurations.

    Parameters
    ----------
    spec : ProblemSpec
        A planar two-link problem with observer A or none.
    box : ParameterBox, optional
        Default: the box of ``[uncertainty]`` (:meth:`ParameterBox.of`).
    grid_step_deg : float
        theta2 grid step over ``[0, pi]``, degrees.
    max_boxes : int
        Cap on the number of sub-boxes.
    tolerance : float
        Relative tolerance of each alpha bisection.
    seed : int
        Seed of the sampled plants of the direct check.

    Returns
    -------
    SetDecayCertificate

    Raises
    ------
    InputError
        Without ``[uncertainty]`` (and no ``box``), for observer B or an arm that is not
        two-link.
    """
    t0 = time.perf_counter()
    box = ParameterBox.of(spec) if box is None else box
    ctx = _context(spec, grid_step_deg)
    n_solves = 0
    boxes_of: dict[tuple[float, ...], PlantDecayCertificate] = {}

    def fail(reason: str, rows: list[_BoxRows]) -> SetDecayCertificate:
        subs = tuple(SubBoxDecay(box=r.box, alpha=0.0, certified=False, P=None,
                                 max_radius=float(np.max(r.radius))) for r in rows)
        return SetDecayCertificate(
            scope="uncertainty set", certified=False, alpha=0.0, common_P=False, P=None,
            box=box, sub_boxes=subs, max_boxes=max_boxes, abscissa=_abscissa(rows),
            worst_check=math.inf, sampled_max_eig=math.nan, n_sampled=0,
            grid_points=int(ctx.grid.size), scaling=np.repeat(ctx.block_scaling, 2),
            n_solves=n_solves, elapsed_s=time.perf_counter() - t0, reason=reason)

    def too_many(n: int, rows: list[_BoxRows], why: str) -> SetDecayCertificate:
        return fail(f"not certified: needed more than {max_boxes} sub-boxes ({why}; {n} "
                    "needed at the stop)", rows)

    def bounded(pending: list[ParameterBox], done: list[_BoxRows]) -> list[_BoxRows] | None:
        while pending:
            rows = _box_rows(ctx, pending.pop())
            if rows.bounded and rows.screened and not rows.hopeless:
                done.append(rows)
            elif not np.any(rows.box.upper > rows.box.lower):
                raise _Unsplittable(rows.box.centre)
            else:
                pending += rows.box.halves(rows.split_axis)
            if len(done) + len(pending) > max_boxes:
                return None
        return done

    try:
        rows = bounded([box], [])
    except _Unsplittable as err:
        return fail(f"not certified: a row of the single plant {_named(err.args[0])} of the "
                    f"set has a between-grid radius no P tolerates on the {ctx.grid.size}-point "
                    "grid; no partition of the box can certify it", [])
    if rows is None:
        return too_many(max_boxes + 1, [], "on wider ones det M_p is not proven positive "
                        "or the radius exceeds what any P tolerates")
    if _abscissa(rows) >= 0:
        return fail(f"not certified: the frozen error system has spectral abscissa "
                    f"{_abscissa(rows):.4g} 1/s >= 0 at a vertex of the polytope of W; no P "
                    "satisfies that row", rows)
    common = certify_plant_decay(_as_system(ctx, rows), tolerance=tolerance,
                                     margin=SET_DECAY_SDP_MARGIN)
    n_solves += common.n_solves
    while not common.certified:
        failed = []
        for r in rows:
            key = _key(r.box)
            if key not in boxes_of:
                boxes_of[key] = certify_plant_decay(_as_system(ctx, [r]), tolerance=tolerance,
                                                    margin=SET_DECAY_SDP_MARGIN)
                n_solves += boxes_of[key].n_solves
            if not boxes_of[key].certified:
                failed.append(r)
        if not failed:
            break
        # a centre plant that fails alone cannot be certified by any partition on this grid
        for r in failed:
            c = r.box.centre
            point = _box_rows(ctx, ParameterBox(lower=c, upper=c))
            alone = certify_plant_decay(_as_system(ctx, [point]), tolerance=1.0,
                                        margin=SET_DECAY_SDP_MARGIN)
            n_solves += alone.n_solves
            if not (point.screened and alone.certified):
                return fail(f"not certified: the decay LMI on the {ctx.grid.size}-point grid "
                            f"has no P even for the single plant {_named(c)} of the set "
                            f"({alone.reason}); no partition of the box can certify it", rows)
        keep = [r for r in rows if all(r is not f for f in failed)]
        try:
            new = bounded([h for r in failed for h in r.box.halves(r.split_axis)], keep)
        except _Unsplittable as err:
            return fail(f"not certified: a row of the single plant {_named(err.args[0])} of "
                        f"the set has a between-grid radius no P tolerates on the "
                        f"{ctx.grid.size}-point grid; no partition of the box can certify it",
                        rows)
        if new is None:
            return too_many(len(keep) + 2 * len(failed), rows,
                            "the LMI of a sub-box is infeasible until its radius shrinks")
        rows = new
        common = certify_plant_decay(_as_system(ctx, rows), tolerance=tolerance,
                                     margin=SET_DECAY_SDP_MARGIN)
        n_solves += common.n_solves
    rng = np.random.default_rng(seed)
    if common.certified:
        subs = tuple(SubBoxDecay(box=r.box, alpha=common.alpha, certified=True, P=None,
                                 max_radius=float(np.max(r.radius))) for r in rows)
        checks = [_sampled_max_eig(ctx, r.box, common.P, common.alpha, rng) for r in rows]
        alpha, P, worst = common.alpha, common.P, common.worst_check
    else:
        certs = [boxes_of[_key(r.box)] for r in rows]
        subs = tuple(SubBoxDecay(box=r.box, alpha=c.alpha, certified=True, P=c.P,
                                 max_radius=float(np.max(r.radius)))
                     for r, c in zip(rows, certs, strict=True))
        checks = [_sampled_max_eig(ctx, r.box, c.P, c.alpha, rng)
                  for r, c in zip(rows, certs, strict=True)]
        alpha, P = min(c.alpha for c in certs), None
        worst = max(c.worst_check for c in certs)
    sampled = max(c for c, _ in checks)
    n_sampled = sum(n for _, n in checks)
    ok = sampled < 0
    return SetDecayCertificate(
        scope="uncertainty set", certified=ok, alpha=alpha if ok else 0.0,
        common_P=common.certified, P=P, box=box, sub_boxes=subs, max_boxes=max_boxes,
        abscissa=_abscissa(rows), worst_check=worst, sampled_max_eig=sampled,
        n_sampled=n_sampled, grid_points=int(ctx.grid.size),
        scaling=np.repeat(ctx.block_scaling, 2), n_solves=n_solves,
        elapsed_s=time.perf_counter() - t0,
        reason="" if ok else (f"the direct check at sampled plants found lambda_max = "
                              f"{sampled:.3g} >= 0 although the proven bound holds: a defect"),
    )


class _Unsplittable(Exception):
    """A sub-box of zero width (a single plant) whose rows no P can satisfy."""


def _named(p: np.ndarray) -> str:
    return ", ".join(f"{n} = {v:.4g}" for n, v in zip(PARAMETER_NAMES, p, strict=True))


def _key(box: ParameterBox) -> tuple[float, ...]:
    return tuple(box.lower.tolist() + box.upper.tolist())


def _abscissa(rows: list[_BoxRows]) -> float:
    if not rows:
        return math.nan
    return float(max(np.max(np.linalg.eigvals(r.A).real) for r in rows))

