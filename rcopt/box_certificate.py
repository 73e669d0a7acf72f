r"""The certificate of a URDF arm over its whole joint box (``rcopt verify`` for n joints).

The planar certificate (:mod:`rcopt.certificate`) covers ``M(q) = M0 + M1 cos(theta2)``. A URDF
arm's inertia depends on every joint after the first, so this module proves what the analysis
needs over the box of the URDF's joint limits, and reduces the error system and the learning
loop to one mode per eigenvalue of the inertia ratio, as :mod:`rcopt.plant_ilc` does for two
links.

**1. The joint box.** Joint ``i`` ranges over ``[lower_i, upper_i]`` of the URDF. A joint that
the model's and the plant's ``M`` do not depend on (symbolically: ``casadi.depends_on``; for a
fixed-base serial arm, the first joint) is left out. A joint whose range is at least a full
turn is replaced by ``[-pi, pi]`` when ``q_i`` enters the SX graphs only through ``sin q_i`` and
``cos q_i`` (checked on the instructions, :func:`trig_only_inputs`): the functions are then
2 pi periodic in it, and ``[-pi, pi]`` takes every value the full range does.

**2. Proven eigenvalue bounds over the box** (:func:`prove_negative`). For a symmetric
``S(q) = a M_n(q) + b M_p(q) + s I`` and a box ``B`` with centre ``c`` and half-widths ``r``:

.. math::

    S(q) = S(c) + \sum_i \partial_i S(c)\,\delta_i + R, \qquad
    |R_{jk}| \le \tfrac12 \sum_{i,l} \overline{|\partial_{il} S_{jk}|}(B)\, r_i r_l

(Taylor with the Lagrange remainder, ``delta = q - c``), where the Hessian magnitudes come from
the interval evaluation (:func:`rcopt.interval.interval_eval`, outward rounding) of CasADi's
exact second derivatives over ``B``, ``|a| H_n + |b| H_p`` entrywise. ``S(c)`` and
``dS(c)`` are enclosed by the same interval evaluation at the point ``c`` (their rounding radius
goes into ``R``). ``lambda_max`` is convex, so the affine part takes its largest eigenvalue at a
vertex of the box. With the congruence ``W = diag(M_p(c))^{-1/2}`` (it keeps the sign of
``S``, and balances joints whose inertias differ by orders of magnitude):

.. math::

    \lambda_{\max}(W S(q) W) \le \max_{v \in \mathrm{vertices}}
    \lambda_{\max}\Big(W\big(S(c) + \textstyle\sum_i \partial_i S(c) \delta_{v,i}\big)W\Big)
    + \|W |R| W\|_\infty + \epsilon

(Weyl, and ``||X||_2 <= max row sum`` for a symmetric non-negative X); ``epsilon`` is
``1e-13 n`` times the Frobenius norms of the terms, far above the error of numpy's symmetric
eigensolver (``O(n eps ||X||)``). If the right-hand side is below 0, ``S(q) < 0`` on all of B.
Boxes that fail are split in half along the joint with the largest share of the slack, until all
are proven, a point with ``lambda_max(S) > 0`` is found (then the claim is false), or the budget
is spent (then the result says so, and by how much the worst box missed).

**3. What is bounded.** The range of rho, the eigenvalues of ``M_p^-1 M_n`` (the generalised
eigenvalues of ``(M_n, M_p)``): ``rho_max <= r`` iff ``M_n - r M_p <= 0`` and ``rho_min >= r``
iff ``r M_p - M_n <= 0``; the candidate ``r`` is the attained extreme (at the sampled points
and every box centre) widened by ``tolerance``, and moved out when a box centre beats it (boxes
proven for the old value stay proven). Likewise the eigenvalue ranges of ``M_n`` and ``M_p``.

**4. The error system, one mode per rho.** With observer A (or none), the same gains on every
joint and the configuration frozen, the plant error system of :mod:`rcopt.plant_lmi`
(state ``[e; de; tau_tilde]``) becomes, in ``s = M_n^-1 tau_tilde`` and with ``R = M_p^-1 M_n``,

.. math::

    \ddot e = -K_p e - K_d \dot e + s, \qquad
    \dot s = (I - R)(-K_d K_p e + (K_p - K_d^2)\dot e + K_d s) - k R s,

a polynomial in R only. R is self-adjoint in the ``M_n`` inner product, so with ``V`` its
``M_n``-orthonormal eigenvectors (``V^T M_n V = I``), ``x = blkdiag(V, V, M_n V) x_hat`` splits
the system into one 3-state mode per rho, :func:`mode_matrix`, affine in rho. A common
``P_m`` with ``A_m(rho)^T P_m + P_m A_m(rho) + 2 alpha P_m < 0`` at ``rho_min`` and ``rho_max``
holds for every rho between (affine in rho), so for every configuration of the box
``V(x) = sum_ab P_m[a, b] x_a^T M_n(q) x_b`` (``x_1, x_2, x_3 = e, de, s``) decays like
``exp(-2 alpha t)`` along the frozen system. Solved with Clarabel, re-checked in numpy.

**5. Learning.** Per mode the learning loop is :mod:`rcopt.plant_ilc`'s, so the proven
:func:`rcopt.plant_ilc.symbol_bound` over the proven rho range bounds the learning symbol of
every mode at every configuration of the box; with no Q-filter and ``delta`` in {0, 1} it bounds
the finite-horizon operator. With a Q-filter or ``delta >= 2`` it does not (the horizon's end
rows): where the symbol is below ``1 - margin`` and the rho range is proven,
:func:`rcopt.plant_ilc_bound.lifted_plant_bound` proves the trial's lifted operator
``Q (I - S_Delta H_rho)`` below it over the same range. The mode split holds for n joints with
the same gains on every joint (the ``M_n``-orthonormal eigenvectors of ``M_p^-1 M_n`` decouple
the lifted n-joint operator into one lifted mode operator per rho), so that bound covers every
mode at every configuration of the box.

Not covered (the certificate says so): observer B, different gains per joint, the torque-form
law, the ISS-gain LMIs, the set ``[uncertainty]`` for URDF arms, and the change of the
Lyapunov function with the configuration (terms of order ``||Mdot||``, of the joint rates, as
the frozen-configuration analysis of the planar plant LMI neglects its ``Mdot`` terms).

Examples
--------
>>> from rcopt.problem import load_problem, problems_dir
>>> from rcopt.box_certificate import joint_box
>>> from rcopt.arms import model_arm, plant_arm
>>> spec = load_problem(problems_dir() / "ur5_painting.toml")
>>> box = joint_box(model_arm(spec), plant_arm(spec))
>>> box.active, box.periodic[1:]
((1, 2, 3, 4, 5), (True, True, True, True, True))
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from rcopt._json import json_ready
from rcopt.errors import InputError
from rcopt.interval import interval_eval

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.problem import ProblemSpec
    from rcopt.robot import RobotModel

__all__ = [
    "JointBox",
    "BoxTerms",
    "Claim",
    "Proof",
    "EigenBound",
    "RhoRange",
    "ModeDecay",
    "BoxCertificate",
    "joint_box",
    "task_joint_box",
    "TASK_BOX_MARGIN_RAD",
    "trig_only_inputs",
    "box_terms",
    "prove_negative",
    "eigen_bound",
    "payload_inertia",
    "rho_range",
    "mode_matrix",
    "mode_decay",
    "certify_urdf_problem",
    "SAFETY",
    "WIDENING",
    "VERIFY_MAX_BOXES",
]

#: Relative safety added to every eigenvalue computed in floating point (``SAFETY * n`` times the
#: Frobenius norms of the terms), far above numpy's ``O(n eps ||X||)`` error.
SAFETY = 1e-13

#: Relative widenings of an attained extreme that :func:`eigen_bound` tries in turn when the
#: budget of the previous one is spent (the boxes proven so far stay proven).
WIDENING = (0.01, 0.05, 0.2, 0.5, 1.0, 2.0, 5.0)


# ============================================================================================
# The joint box
# ============================================================================================


def trig_only_inputs(f: ca.Function, index: int = 0) -> np.ndarray:
    """Which nonzeros of input ``index`` of an SX Function enter only through sin and cos.

    Parameters
    ----------
    f : casadi.Function
        An SX Function.
    index : int
        The input.

    Returns
    -------
    numpy.ndarray of bool, shape (nnz of the input,)
        True where every instruction reading that input element is ``OP_SIN`` or ``OP_COS``
        (the function is then 2 pi periodic in it).
    """
    ok = np.ones(f.nnz_in(index), dtype=bool)
    holder: dict[int, int] = {}
    for i in range(f.n_instructions()):
        op = f.instruction_id(i)
        if op == ca.OP_INPUT:
            a = f.instruction_input(i)
            o = f.instruction_output(i)
            if a[0] == index:
                holder[o[0]] = a[1]
            else:
                holder.pop(o[0], None)
            continue
        if op == ca.OP_OUTPUT:
            a = f.instruction_input(i)
            if a[0] in holder:
                ok[holder[a[0]]] = False
            continue
        if op != ca.OP_CONST:
            for w in f.instruction_input(i):
                if w in holder and op not in (ca.OP_SIN, ca.OP_COS):
                    ok[holder[w]] = False
        for w in f.instruction_output(i):
            holder.pop(w, None)  # the work slot now holds something else
    return ok


@dataclass(frozen=True, kw_only=True)
class JointBox:
    """The joint box a URDF certificate covers.

    Attributes
    ----------
    names : tuple of str
        Joint names, base to tip.
    lower, upper : tuple of float
        The URDF's position limits, rad (``-inf``, ``inf`` for a continuous joint).
    active : tuple of int
        Joints (0-based) that ``M_n`` or ``M_p`` depends on; the others do not enter.
    domain_lo, domain_hi : tuple of float
        The range covered for each active joint, rad: the URDF's, or ``[-pi, pi]`` for a
        periodic joint whose range is a full turn or more.
    periodic : tuple of bool
        Per joint: ``M_n`` and ``M_p`` see it through sin and cos only.
    label : str
        What the box is, in words: ``"its joint box"`` (the URDF's limits), or the task's
        joint box (:func:`task_joint_box`).
    """

    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    active: tuple[int, ...]
    domain_lo: tuple[float, ...]
    domain_hi: tuple[float, ...]
    periodic: tuple[bool, ...]
    label: str = "its joint box"

    def contains(self, q: Any, tol: float = 0.0) -> np.ndarray:
        """Per row of ``q`` (shape (m, n), rad): whether its active joints lie in the box
        within ``tol`` (a joint M sees through sin and cos only: up to whole turns); shape
        (m,)."""
        Q = np.atleast_2d(np.asarray(q, dtype=float))
        ok = np.ones(Q.shape[0], dtype=bool)
        for k, j in enumerate(self.active):
            lo, hi = self.domain_lo[k], self.domain_hi[k]
            x = Q[:, j]
            if self.periodic[j]:
                if hi - lo >= 2 * math.pi - 1e-12:
                    continue
                x = lo - tol + np.mod(x - (lo - tol), 2 * math.pi)  # the turn nearest above lo
            ok &= (x >= lo - tol) & (x <= hi + tol)
        return ok

    def describe(self) -> str:
        """The box in words (for the outputs)."""
        out = []
        for k, j in enumerate(self.active):
            out.append(f"{self.names[j]} in [{self.domain_lo[k]:.4g}, {self.domain_hi[k]:.4g}]")
        left = [self.names[j] for j in range(len(self.names)) if j not in self.active]
        text = ", ".join(out)
        if left:
            text += f" ({', '.join(left)}: M does not depend on it, any value)"
        return text


def joint_box(model: RobotModel, plant: RobotModel) -> JointBox:
    """The joint box of a URDF arm: its limits, the joints M depends on, periodic reduction.

    Parameters
    ----------
    model, plant : rcopt.urdf.UrdfArm
        The controller's model and the plant (same joints).

    Returns
    -------
    JointBox
    """
    lim = model.limits
    n = model.n_joints
    q = ca.SX.sym("q", n)
    Mn, Mp = model.M(q), plant.M(q)
    active = tuple(j for j in range(n) if ca.depends_on(Mn, q[j]) or ca.depends_on(Mp, q[j]))
    trig = trig_only_inputs(model.M) & trig_only_inputs(plant.M)
    lo, hi = [], []
    for j in active:
        a, b = float(lim.lower[j]), float(lim.upper[j])
        if trig[j] and not (b - a < 2 * math.pi):
            a, b = -math.pi, math.pi
        if not (math.isfinite(a) and math.isfinite(b)):
            raise InputError(
                f"{model.path}: joint {lim.names[j]!r} has limits [{a}, {b}] and M does not "
                "see it through sin and cos only; expected finite limits."
            )
        lo.append(a)
        hi.append(b)
    return JointBox(
        names=tuple(lim.names), lower=tuple(float(x) for x in lim.lower),
        upper=tuple(float(x) for x in lim.upper), active=active, domain_lo=tuple(lo),
        domain_hi=tuple(hi), periodic=tuple(bool(t) for t in trig),
    )


#: Margin of the task's joint box around the joint range of the path's inverse kinematics,
#: rad (:func:`task_joint_box`): room for a designed reference's departure from the path's
#: inverse kinematics between the knots and for the tracking error of the trials.
TASK_BOX_MARGIN_RAD = 0.1


def task_joint_box(spec: ProblemSpec, margin_rad: float = TASK_BOX_MARGIN_RAD) -> JointBox:
    """The joint box a task visits: the range of :func:`rcopt.ik.path_ik` of its ``[path]``
    (every breakpoint and every ``[path].ik_step_m`` along each move, in the configuration
    branch the design keeps), widened by ``margin_rad`` on each side and cut to the URDF's
    limits.

    The certificate over it covers the configurations the arm is in while it stays in the box;
    whether it does is a fact about the designed references and the trials, checked where they
    are known (:func:`rcopt.pipeline.design` checks the references and the first and last
    trials).

    Parameters
    ----------
    spec : ProblemSpec
        A URDF arm with a 3-D ``[path]``.
    margin_rad : float
        Added below and above the range of every joint, rad.

    Returns
    -------
    JointBox
        ``label`` names the box and its margin.
    """
    from rcopt.arms import model_arm, plant_arm
    from rcopt.ik import path_ik

    model, plant = model_arm(spec), plant_arm(spec)
    whole = joint_box(model, plant)
    Q = np.asarray(path_ik(spec, model).q, dtype=float)
    lo, hi = Q.min(axis=0) - margin_rad, Q.max(axis=0) + margin_rad
    dlo, dhi = [], []
    for a, b, j in zip(whole.domain_lo, whole.domain_hi, whole.active, strict=True):
        if whole.periodic[j] and b - a >= 2 * math.pi - 1e-12:  # seen through sin and cos only
            a, b = (float(lo[j]), float(hi[j])) if hi[j] - lo[j] < 2 * math.pi else (a, b)
        else:  # within the URDF's limits
            a, b = max(a, float(lo[j])), min(b, float(hi[j]))
        dlo.append(a)
        dhi.append(b)
    return dataclasses.replace(
        whole, domain_lo=tuple(dlo), domain_hi=tuple(dhi),
        label=(f"the task's joint box (the joint range of the path's inverse kinematics "
               f"{margin_rad:g} rad wider on each side)"),
    )


# ============================================================================================
# M, its gradient and Hessian as one SX Function of the active joints
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class BoxTerms:
    """Two symmetric matrices of the active joints with their gradients and Hessians, as one SX
    Function: ``A(q)`` (positive definite: ``M_n``) and ``B(q)`` (``M_p``, or the payload's
    ``M_p - s M_n``).

    ``fun(qa) -> out`` with ``out`` the upper triangles (column by column) of A and B, then
    ``d/dqa`` of both (``(n_t, d)`` each, column-major), then the Hessians (``(n_t d, d)`` each).
    The inactive joints are fixed at 0 (M does not depend on them).
    """

    n: int
    d: int
    fun: ca.Function = field(repr=False)
    point_fun: ca.Function = field(repr=False)
    """The first four parts only (A, B and their gradients): for the enclosure at a point."""
    rows: np.ndarray = field(repr=False)
    cols: np.ndarray = field(repr=False)
    nz: np.ndarray = field(repr=False)
    n_instructions: int = 0

    def unpack(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        """Split the dense output (``(b, size)``) into matrices.

        Returns ``A``, ``B`` (b, n, n), ``dA``, ``dB`` (b, d, n, n), ``HA``, ``HB``
        (b, d, d, n, n).
        """
        b = flat.shape[0]
        n, d = self.n, self.d
        nt = self.rows.size
        parts = np.split(flat, np.cumsum([nt, nt, nt * d, nt * d, nt * d * d]), axis=1)

        def sym(v: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
            out = np.zeros((b, *lead, n, n))
            out[..., self.rows, self.cols] = v
            out[..., self.cols, self.rows] = v
            return out

        jac = lambda v: v.reshape(b, d, nt)  # noqa: E731  column-major: [i][t]
        hes = lambda v: v.reshape(b, d, d, nt)  # noqa: E731  column-major: [l][i][t]
        return {
            "A": sym(parts[0], ()), "B": sym(parts[1], ()),
            "dA": sym(jac(parts[2]), (d,)), "dB": sym(jac(parts[3]), (d,)),
            "HA": sym(hes(parts[4]), (d, d)), "HB": sym(hes(parts[5]), (d, d)),
        }

    def _pad(self, flat: np.ndarray) -> np.ndarray:
        full = np.zeros((flat.shape[0], self.fun.numel_out(0)))
        full[:, : flat.shape[1]] = flat
        return full

    def values(self, qa: np.ndarray) -> dict[str, np.ndarray]:
        """A, B and their gradients at points ``qa`` (b, d), in floating point (the Hessian
        parts of :meth:`unpack`'s layout are zero)."""
        out = self.point_fun.map(qa.shape[0])(np.asarray(qa, dtype=float).T)
        return self.unpack(self._pad(np.asarray(ca.densify(out)).T))

    def enclose(self, lo: np.ndarray, hi: np.ndarray, *, point: bool = False
                ) -> tuple[dict, dict]:
        """Interval enclosures of every term over boxes ``[lo, hi]`` (b, d): (lower, upper).

        With ``point``, only A, B and their gradients (the Hessian parts are zero).
        """
        f = self.point_fun if point else self.fun
        L, H = interval_eval(f, [lo], [hi])
        b = lo.shape[0]
        size = f.numel_out(0)
        nz = np.asarray(f.sparsity_out(0).find(), dtype=int)
        dl, dh = np.zeros((b, size)), np.zeros((b, size))
        dl[:, nz], dh[:, nz] = L[0], H[0]
        return self.unpack(self._pad(dl)), self.unpack(self._pad(dh))


def box_terms(A: ca.SX, B: ca.SX, q: ca.SX, box: JointBox) -> BoxTerms:
    """Build :class:`BoxTerms` for two symmetric SX matrices of ``q`` and their joint box."""
    n, d = A.shape[0], len(box.active)
    qa = ca.SX.sym("qa", d)
    qfull = ca.SX.zeros(q.shape[0])
    for k, j in enumerate(box.active):
        qfull[j] = qa[k]
    A = ca.substitute(A, q, qfull)
    B = ca.substitute(B, q, qfull)
    rows, cols = np.triu_indices(n)
    order = np.lexsort((rows, cols))  # column by column
    rows, cols = rows[order], cols[order]

    def tri(M: ca.SX) -> ca.SX:
        return ca.vertcat(*[M[int(i), int(j)] for i, j in zip(rows, cols, strict=True)])

    va, vb = tri(A), tri(B)
    Ja, Jb = ca.jacobian(va, qa), ca.jacobian(vb, qa)
    Ha, Hb = ca.jacobian(ca.vec(Ja), qa), ca.jacobian(ca.vec(Jb), qa)
    out = ca.cse(ca.vertcat(va, vb, ca.vec(Ja), ca.vec(Jb), ca.vec(Ha), ca.vec(Hb)))
    fun = ca.Function("box_terms", [qa], [out], ["qa"], ["terms"])
    first = ca.cse(ca.vertcat(va, vb, ca.vec(Ja), ca.vec(Jb)))
    point_fun = ca.Function("box_point_terms", [qa], [first], ["qa"], ["terms"])
    nz = np.asarray(fun.sparsity_out(0).find(), dtype=int)
    return BoxTerms(n=n, d=d, fun=fun, point_fun=point_fun, rows=rows, cols=cols, nz=nz,
                    n_instructions=int(fun.n_instructions()))


# ============================================================================================
# Proving S(q) = a A + b B + s I < 0 on the box, by branch and bound
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class Claim:
    """``lambda_max(a A(q) + b B(q) + s I) < 0`` for every q of the box."""

    a: float
    b: float
    s: float


def _mag(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.maximum(np.abs(lo), np.abs(hi))


def _box_upper(terms: BoxTerms, claim: Claim, c: np.ndarray, r: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Proven upper bound of lambda_max(W S W) on each box, its value at the centre, and each
    joint's share of the bound's slack (for the split). c, r: (b, d)."""
    n, d = terms.n, terms.d
    pl, ph = terms.enclose(c, c, point=True)  # the point values, enclosed (rounding included)
    bl, bh = terms.enclose(c - r, c + r)
    a, b_, s = claim.a, claim.b, claim.s

    def point(key: str) -> tuple[np.ndarray, np.ndarray]:
        mid = 0.5 * a * (pl[key + "A"] + ph[key + "A"]) + 0.5 * b_ * (pl[key + "B"]
                                                                       + ph[key + "B"])
        rad = 0.5 * abs(a) * (ph[key + "A"] - pl[key + "A"]) + 0.5 * abs(b_) * (
            ph[key + "B"] - pl[key + "B"])
        return mid, rad

    S0, S0r = point("")
    dS, dSr = point("d")
    S0 = S0 + s * np.eye(n)
    Hmag = abs(a) * _mag(bl["HA"], bh["HA"]) + abs(b_) * _mag(bl["HB"], bh["HB"])
    # the congruence W = diag(A(c))^-1/2 (non-negative, so |W| R |W| loses nothing)
    diag = 0.5 * (pl["A"] + ph["A"])[:, np.arange(n), np.arange(n)]
    Wm = np.einsum("bi,ij->bij", 1.0 / np.sqrt(diag), np.eye(n))
    Wa = Wm

    def cong(X: np.ndarray, absolute: bool = False) -> np.ndarray:
        Wl = Wa if absolute else Wm
        Wl = Wl.reshape(Wl.shape[0], *([1] * (X.ndim - 3)), n, n)
        return Wl @ X @ np.swapaxes(Wl, -1, -2)

    # remainder: 1/2 sum_il |H_il| r_i r_l, plus the point values' rounding radius; bounded
    # entrywise after the congruence by |W| R |W|^T
    rr = r[:, :, None] * r[:, None, :]
    Rm = 0.5 * np.einsum("bil,biljk->bjk", rr, Hmag)
    Rm = Rm + S0r + np.einsum("bi,bijk->bjk", r, dSr)
    rem = np.max(np.sum(cong(Rm, True), axis=2), axis=1) * (1 + 1e-12)
    # the affine part at the vertices (lambda_max is convex)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=d)))  # (V, d)
    WS0, WdS = cong(S0), cong(dS)
    Sv = WS0[:, None] + np.einsum("vi,bi,bijk->bvjk", signs, r, WdS)
    lam = np.linalg.eigvalsh(Sv)[..., -1]  # (b, V)
    scale = np.sqrt(np.sum(cong(np.abs(S0), True) ** 2, axis=(1, 2))) + np.einsum(
        "bi,bi->b", r, np.sqrt(np.sum(cong(np.abs(dS), True) ** 2, axis=(2, 3))))
    upper = np.max(lam, axis=1) + rem + SAFETY * n * scale
    centre = np.linalg.eigvalsh(WS0)[:, -1]
    # each joint's share of the remainder (the part the vertices do not capture)
    Hw = np.max(np.sum(cong(Hmag, True), axis=4), axis=3)  # (b, d, d)
    second = 0.5 * np.einsum("bi,bl,bil->bi", r, r, Hw)
    first = r * np.linalg.norm(WdS, 2, axis=(2, 3))
    second = second + 1e-3 * first
    return upper, centre, first + second


@dataclass(frozen=True, kw_only=True)
class Proof:
    """The outcome of :func:`prove_negative`.

    Attributes
    ----------
    proven : bool
        The claim holds on the whole box.
    counterexample : numpy.ndarray or None, shape (d,)
        A box centre where the claim fails (then it is false).
    n_boxes : int
        Boxes evaluated.
    worst_excess : float
        Largest proven bound among the boxes left open (``-inf`` when proven).
    worst_box : (centre, half-widths) or None
        That box.
    """

    proven: bool
    counterexample: np.ndarray | None
    n_boxes: int
    worst_excess: float
    worst_box: tuple[np.ndarray, np.ndarray] | None


def prove_negative(
    terms: BoxTerms,
    box: JointBox,
    claim: Claim,
    *,
    initial: int = 2,
    max_boxes: int = 200_000,
    batch: int = 2048,
    pending: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[Proof, list[tuple[np.ndarray, np.ndarray]]]:
    """Prove ``lambda_max(a A + b B + s I) < 0`` on the whole box, by branch and bound.

    The box is cut into ``initial`` parts per active joint; a box whose proven bound is not
    below 0 is halved along the joint with the largest share of the bound.

    Returns
    -------
    (Proof, list)
        The proof and the boxes still open, as ``(centres, half-widths)`` arrays (empty when
        proven; after a counterexample the rest stays open, so that a weaker claim can go on
        from them: a box proven for a claim stays proven for a weaker one).
    """
    d = terms.d
    if pending is None:
        lo = np.asarray(box.domain_lo)
        hi = np.asarray(box.domain_hi)
        edges = [np.linspace(lo[k], hi[k], initial + 1) for k in range(d)]
        cs = np.array(list(itertools.product(*[0.5 * (e[1:] + e[:-1]) for e in edges])))
        rs = np.tile(0.5 * (hi - lo) / initial, (cs.shape[0], 1))
        queue = [(cs, rs)]
    else:
        queue = list(pending)
    total = 0
    while queue:
        c = np.concatenate([q[0] for q in queue])
        r = np.concatenate([q[1] for q in queue])
        queue = [(c[batch:], r[batch:])] if c.shape[0] > batch else []
        c, r = c[:batch], r[:batch]
        total += c.shape[0]
        upper, centre, share = _box_upper(terms, claim, c, r)
        i = int(np.argmax(centre))
        if centre[i] > 0:
            return Proof(proven=False, counterexample=c[i].copy(), n_boxes=total,
                         worst_excess=float(upper[i]), worst_box=(c[i], r[i])), [(c, r)] + queue
        fail = upper >= 0
        if not np.any(fail):
            continue
        if total >= max_boxes:
            j = int(np.argmax(upper))
            return Proof(proven=False, counterexample=None, n_boxes=total,
                         worst_excess=float(upper[j]), worst_box=(c[j].copy(), r[j].copy())
                         ), [(c[fail], r[fail])] + queue
        cf, rf, sf = c[fail], r[fail], share[fail]
        k = np.argmax(sf, axis=1)
        idx = np.arange(k.size)
        half = rf.copy()
        half[idx, k] *= 0.5
        step = np.zeros_like(rf)
        step[idx, k] = half[idx, k]
        queue.insert(0, (np.concatenate([cf - step, cf + step]), np.concatenate([half, half])))
    return Proof(proven=True, counterexample=None, n_boxes=total, worst_excess=-math.inf,
                 worst_box=None), []


# ============================================================================================
# The bounds a certificate needs
# ============================================================================================


@dataclass(frozen=True, kw_only=True)
class EigenBound:
    """A proven bound of an eigenvalue extreme over the joint box.

    Attributes
    ----------
    name : str
        What is bounded (``"mu_max"``: largest generalised eigenvalue of ``(B, A)``, ...).
    side : str
        ``"upper"`` (``value`` bounds a maximum from above) or ``"lower"``.
    proven : bool
        The bound holds on the whole box (False: ``reason`` says why the proof did not close,
        and ``value`` is only the candidate that was tried).
    value : float
        The bound.
    attained : float
        The extreme attained at a point of the box (the truth lies between the two).
    at_q : tuple of float
        Where it is attained (all joints, rad; joints M does not depend on at 0).
    n_boxes : int
        Boxes evaluated.
    reason : str
        Empty when proven.
    elapsed_s : float
        Wall time, s.
    """

    name: str
    side: str
    proven: bool
    value: float
    attained: float
    at_q: tuple[float, ...]
    n_boxes: int
    reason: str
    elapsed_s: float
    tolerance: float = 0.0
    """The relative widening of ``attained`` that was proven (or last tried)."""


def _extremes(terms: BoxTerms, qa: np.ndarray, pencil: bool) -> np.ndarray:
    """Eigenvalues (ascending) of ``A^-1 B`` (pencil) or of ``A``, at points ``qa``."""
    t = terms.values(qa)
    if not pencil:
        return np.linalg.eigvalsh(t["A"])
    Li = np.linalg.inv(np.linalg.cholesky(t["A"]))
    return np.linalg.eigvalsh(Li @ t["B"] @ np.swapaxes(Li, -1, -2))


def _full_q(box: JointBox, qa: np.ndarray) -> tuple[float, ...]:
    q = np.zeros(len(box.names))
    q[list(box.active)] = qa
    return tuple(float(x) for x in q)


def eigen_bound(
    terms: BoxTerms,
    box: JointBox,
    side: str,
    *,
    pencil: bool = True,
    tolerance: float = 1e-3,
    samples: int = 4000,
    max_boxes: int = 100_000,
    seed: int = 0,
) -> EigenBound:
    """Prove the largest (``side="upper"``) or smallest (``"lower"``) eigenvalue over the box.

    The eigenvalues are the generalised ones of ``(B, A)`` (``pencil``: ``B x = mu A x``, A
    positive definite) or those of A. The candidate is the extreme attained at ``samples``
    random points (seeded) widened by ``tolerance`` (relative); when a box centre beats it, it
    moves out there, keeping the boxes already proven (:func:`prove_negative`).
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(box.domain_lo), np.asarray(box.domain_hi)
    qs = rng.uniform(lo, hi, size=(samples, terms.d))
    vals = _extremes(terms, qs, pencil)
    pick = vals[:, -1] if side == "upper" else vals[:, 0]
    i = int(np.argmax(pick) if side == "upper" else np.argmin(pick))
    att, at = float(pick[i]), qs[i]
    name = ("mu" if pencil else "lambda") + ("_max" if side == "upper" else "_min")
    pending = None
    total = 0
    stages = [t for t in WIDENING if t > tolerance]
    tol = tolerance
    per_stage = max_boxes // (len(stages) + 1)
    used = 0
    while True:
        grow = tol * abs(att) if att != 0 else tol
        v = att + grow if side == "upper" else att - grow
        # upper: B - v A < 0 (pencil) or A - v I < 0; lower: v A - B < 0 or v I - A < 0
        if pencil:
            claim = Claim(a=-v, b=1.0, s=0.0) if side == "upper" else Claim(a=v, b=-1.0, s=0.0)
        else:
            claim = Claim(a=1.0, b=0.0, s=-v) if side == "upper" else Claim(a=-1.0, b=0.0, s=v)
        proof, pending = prove_negative(terms, box, claim, pending=pending,
                                        max_boxes=max(per_stage - used, 1))
        total += proof.n_boxes
        used += proof.n_boxes
        if proof.proven:
            return EigenBound(name=name, side=side, proven=True, value=v, attained=att,
                              at_q=_full_q(box, at), n_boxes=total, reason="",
                              elapsed_s=time.perf_counter() - t0, tolerance=tol)
        if proof.counterexample is not None:
            e = _extremes(terms, proof.counterexample[None], pencil)[0]
            nv = float(e[-1] if side == "upper" else e[0])
            if (side == "upper" and nv > att) or (side == "lower" and nv < att):
                att, at = nv, proof.counterexample
                continue
        if stages and proof.counterexample is None:
            # the budget of this candidate is spent: a weaker claim goes on from the open boxes
            tol = stages.pop(0)
            used = 0
            continue
        c, rr = proof.worst_box if proof.worst_box is not None else (np.zeros(terms.d),) * 2
        return EigenBound(
            name=name, side=side, proven=False, value=v, attained=att, at_q=_full_q(box, at),
            n_boxes=total, elapsed_s=time.perf_counter() - t0, tolerance=tol,
            reason=(f"the proof of {name} {'<=' if side == 'upper' else '>='} {v:.6g} (the "
                    f"attained {att:.6g} widened by {100 * tol:g} %) did not close within "
                    f"{total} boxes: on the box centred at {np.round(c, 4).tolist()} rad "
                    f"(half-widths {np.round(rr, 4).tolist()}) its proven largest eigenvalue "
                    f"is {proof.worst_excess:.3g} > 0 (after the congruence by diag(A)^-1/2), "
                    "where it must be below 0"),
        )


@dataclass(frozen=True, kw_only=True)
class RhoRange:
    """The proven range of rho, the eigenvalues of ``M_p^-1 M_n``, over the joint box.

    Attributes
    ----------
    rho_min, rho_max : float
        The proven range (valid when ``proven``).
    attained_min, attained_max : float
        Values attained at points of the box.
    proven : bool
        Both ends are proven.
    method : str
        How, in words.
    bounds : tuple of EigenBound
        The branch-and-bound results behind it.
    reason : str
        Why not proven (empty when proven).
    box : JointBox
        The box covered.
    n_instructions : int
        Size of the SX Function evaluated on intervals.
    elapsed_s : float
        Wall time, s.
    """

    rho_min: float
    rho_max: float
    attained_min: float
    attained_max: float
    proven: bool
    method: str
    bounds: tuple[EigenBound, ...]
    reason: str
    box: JointBox
    n_instructions: int
    elapsed_s: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, every field."""
        import dataclasses

        return json_ready(dataclasses.asdict(self))


def _uniform_scale(spec: ProblemSpec) -> float | None:
    ms = spec.plant.mass_scale
    if ms is None:
        return 1.0
    vals = np.atleast_1d(np.asarray(ms, dtype=float))
    return float(vals[0]) if np.all(vals == vals[0]) else None


def payload_inertia(model: RobotModel, mass_kg: float, offset_m: Any, q: ca.SX) -> ca.SX:
    """``m J_c(q)^T J_c(q)``: the joint-space inertia of a point mass fixed to the tool.

    ``J_c`` is the Jacobian of the point ``tip(q) + tip_rotation(q) offset``; the kinetic
    energy of the point is ``m |J_c dq|^2 / 2``, so this matrix is positive semidefinite with
    rank at most 3 by construction.
    """
    c = model.tip(q) + ca.mtimes(model.tip_rotation(q), ca.DM(np.asarray(offset_m, float)))
    J = ca.jacobian(c, q)
    return float(mass_kg) * ca.mtimes(J.T, J)


def rho_range(
    spec: ProblemSpec, *, scope: str = "plant", tolerance: float = 1e-3,
    max_boxes: int = 100_000, box: JointBox | None = None,
) -> RhoRange:
    """The proven range of the eigenvalues of ``M_p^-1 M_n`` over a URDF arm's joint box.

    ``scope="nominal"``: rho = 1. ``"plant"``: if the plant is the model with every link
    ``s`` times heavier and a point payload (``[plant]`` of a URDF arm with one mass scale),
    ``M_p = s M_n + P`` with ``P`` the payload's inertia (:func:`payload_inertia`, positive
    semidefinite), so ``rho = 1 / (s + mu)`` with ``mu`` the eigenvalues of ``M_n^-1 P``:
    ``mu >= 0`` (P >= 0) gives ``rho_max = 1/s`` (attained wherever P is singular: always, for
    more than 3 joints), and ``mu_max`` is proven by branch and bound. Otherwise the eigenvalue
    range of ``M_n^-1 M_p`` is proven directly (its correlation between model and plant is lost
    in the remainder, so the proof needs many more boxes). ``box``: a smaller box to cover
    (:func:`task_joint_box`), default the URDF's (:func:`joint_box`).
    """
    from rcopt.arms import model_arm, plant_arm

    t0 = time.perf_counter()
    model, plant = model_arm(spec), plant_arm(spec)
    box = joint_box(model, plant) if box is None else box
    n = model.n_joints
    q = ca.SX.sym("q", n)
    if scope == "nominal":
        return RhoRange(rho_min=1.0, rho_max=1.0, attained_min=1.0, attained_max=1.0,
                        proven=True, method="the nominal model: M_p = M_n, rho = 1", bounds=(),
                        reason="", box=box, n_instructions=0,
                        elapsed_s=time.perf_counter() - t0)
    s = _uniform_scale(spec)
    pl = spec.plant
    if s is not None:
        P = payload_inertia(model, pl.payload_kg, pl.payload_offset_m, q)
        # guard: the plant rcopt simulates is exactly this (checked at sampled points)
        rng = np.random.default_rng(1)
        qs = rng.uniform(-math.pi, math.pi, size=(20, n))
        Pf = ca.Function("P", [q], [P])
        for qq in qs:
            Mp = np.asarray(plant.M(qq))
            err = np.linalg.norm(Mp - s * np.asarray(model.M(qq)) - np.asarray(Pf(qq)))
            if err > 1e-9 * np.linalg.norm(Mp):
                raise InputError(
                    f"{spec.source}: the plant's M_p differs from {s} M_n + payload inertia by "
                    f"{err:.3g} at q = {np.round(qq, 3).tolist()}; expected the plant of "
                    "[plant] to be the model with scaled links and a point payload."
                )
        if pl.payload_kg == 0:
            return RhoRange(
                rho_min=1.0 / s, rho_max=1.0 / s, attained_min=1.0 / s, attained_max=1.0 / s,
                proven=True, method=f"M_p = {s:g} M_n exactly (one mass scale, no payload)",
                bounds=(), reason="", box=box, n_instructions=0,
                elapsed_s=time.perf_counter() - t0)
        terms = box_terms(model.M(q), P, q, box)
        up = eigen_bound(terms, box, "upper", tolerance=tolerance, max_boxes=max_boxes)
        rmin, amin = 1.0 / (s + up.value), 1.0 / (s + up.attained)
        rmax = 1.0 / s
        amax = rmax if n > 3 else 1.0 / (s + float(np.min(_extremes(terms, np.zeros((1, terms.d)),
                                                                       True))))
        method = (f"M_p = {s:g} M_n + P, P = m J_c^T J_c >= 0 the payload's inertia "
                  f"({pl.payload_kg:g} kg at {list(pl.payload_offset_m)} m in the tool frame): "
                  f"rho = 1/({s:g} + mu), mu the eigenvalues of M_n^-1 P; mu >= 0 "
                  f"(P >= 0, rank <= 3) and mu_max <= {up.value:.6g} by branch and bound over "
                  f"{up.n_boxes} boxes")
        return RhoRange(rho_min=rmin, rho_max=rmax, attained_min=amin, attained_max=amax,
                        proven=up.proven, method=method, bounds=(up,), reason=up.reason,
                        box=box, n_instructions=terms.n_instructions,
                        elapsed_s=time.perf_counter() - t0)
    terms = box_terms(model.M(q), plant.M(q), q, box)
    up = eigen_bound(terms, box, "upper", tolerance=tolerance, max_boxes=max_boxes)
    lo = eigen_bound(terms, box, "lower", tolerance=tolerance, max_boxes=max_boxes)
    # rho = 1 / mu, mu the eigenvalues of M_n^-1 M_p
    return RhoRange(
        rho_min=1.0 / up.value, rho_max=1.0 / lo.value if lo.value > 0 else math.inf,
        attained_min=1.0 / up.attained, attained_max=1.0 / lo.attained,
        proven=up.proven and lo.proven and lo.value > 0,
        method=("the eigenvalue range of M_n^-1 M_p by branch and bound over "
                f"{up.n_boxes + lo.n_boxes} boxes"),
        bounds=(up, lo), reason="; ".join(b.reason for b in (up, lo) if b.reason), box=box,
        n_instructions=terms.n_instructions, elapsed_s=time.perf_counter() - t0)


# ============================================================================================
# The error system, one mode per rho: the decay-rate LMI
# ============================================================================================


def mode_matrix(rho: float, *, Kp: float, Kd: float, observer_gain: float | None) -> np.ndarray:
    r"""The error system of one mode of ``M_p^-1 M_n`` (module docstring, part 4).

    .. math::

        A_m(\rho) = \begin{bmatrix} 0 & 1 & 0 \\ -K_p & -K_d & 1 \\
        -(1-\rho) K_d K_p & (1-\rho)(K_p - K_d^2) & (1-\rho) K_d - k \rho \end{bmatrix}

    on ``[e, de, s]``, ``s = M_n^-1 tau_tilde`` in the mode's coordinates; without the observer
    ``[[0, 1], [-rho Kp, -rho Kd]]`` on ``[e, de]``. Affine in rho.
    """
    if observer_gain is None:
        return np.array([[0.0, 1.0], [-rho * Kp, -rho * Kd]])
    k, one = float(observer_gain), 1.0 - rho
    return np.array([
        [0.0, 1.0, 0.0],
        [-Kp, -Kd, 1.0],
        [-one * Kd * Kp, one * (Kp - Kd * Kd), one * Kd - k * rho],
    ])


@dataclass(frozen=True, kw_only=True)
class ModeDecay:
    """The decay rate of every mode with rho in a range, with one Lyapunov matrix.

    Attributes
    ----------
    certified : bool
        A P was found and passed the numpy re-check at both ends of the rho range.
    alpha : float
        The certified decay rate, 1/s: ``V = sum_ab P[a, b] x_a^T M_n(q) x_b`` decays like
        ``exp(-2 alpha t)`` for the frozen error system at every configuration of the box.
    P : numpy.ndarray or None, shape (3, 3) (or (2, 2) without observer)
        The mode Lyapunov matrix.
    abscissa : float
        Largest real part of the mode eigenvalues over the range (sampled: no certificate can
        beat it).
    worst_check : float
        Largest eigenvalue of ``A_m^T P + P A_m + 2 alpha P`` at the two ends (below 0).
    rho_min, rho_max : float
        The range covered.
    n_solves : int
        Clarabel solves of the bisection.
    reason : str
        Empty when certified.
    elapsed_s : float
        Wall time, s.
    """

    certified: bool
    alpha: float
    P: np.ndarray | None
    abscissa: float
    worst_check: float
    rho_min: float
    rho_max: float
    n_solves: int
    reason: str
    elapsed_s: float


def mode_decay(
    rho_min: float, rho_max: float, *, Kp: float, Kd: float, observer_gain: float | None,
    margin: float = 1e-6, tolerance: float = 0.02, max_solves: int = 20,
) -> ModeDecay:
    """Largest decay rate with one P for every mode with rho in ``[rho_min, rho_max]``.

    ``A_m(rho)^T P + P A_m(rho) + 2 alpha P <= -margin I`` at both ends (affine in rho, so on
    the whole range), ``I <= P <= t I`` with t minimised; Clarabel through the SDP builder of
    :mod:`rcopt.stability`, alpha by bisection; each step counts only if numpy re-checks it.
    """
    from rcopt.stability import LmiSettings, _Lmis

    t0 = time.perf_counter()
    kw = {"Kp": float(Kp), "Kd": float(Kd), "observer_gain": observer_gain}
    ends = [mode_matrix(r, **kw) for r in dict.fromkeys((rho_min, rho_max))]
    grid = np.linspace(rho_min, rho_max, 201)
    abscissa = max(float(np.max(np.linalg.eigvals(mode_matrix(r, **kw)).real)) for r in grid)
    nx = ends[0].shape[0]
    eye = np.eye(nx)
    basis = []
    for i in range(nx):
        for j in range(i, nx):
            E = np.zeros((nx, nx))
            E[i, j] = E[j, i] = 1.0
            basis.append(E)
    basis = np.array(basis)
    nb = basis.shape[0]
    P_c = np.concatenate([basis, np.zeros((1, nx, nx))])
    t_c = np.zeros((nb + 1, nx, nx))
    t_c[nb] = eye
    prog = _Lmis(nb + 1)
    prog.psd(P_c, -eye)
    prog.psd(t_c - P_c, 0.0 * eye)
    for A in ends:
        lin = np.concatenate([np.einsum("ji,bjk->bik", A, basis) + basis @ A,
                              np.zeros((1, nx, nx))])
        prog.psd(-lin, -margin * eye, param_coeff=-2.0 * P_c)
    objective = np.zeros(nb + 1)
    objective[nb] = 1.0
    options = LmiSettings().solver_options
    n_solves = 0

    def check(P: np.ndarray, alpha: float) -> float:
        P = 0.5 * (P + P.T)
        if np.linalg.eigvalsh(P)[0] <= 0:
            return math.inf
        return max(float(np.linalg.eigvalsh(A.T @ P + P @ A + 2 * alpha * P)[-1]) for A in ends)

    def attempt(alpha: float) -> tuple[np.ndarray | None, float]:
        nonlocal n_solves
        n_solves += 1
        _, z = prog.solve(objective, options, t=alpha)
        if z is None:
            return None, math.inf
        P = np.tensordot(z[:nb], basis, axes=1)
        return P, check(P, alpha)

    need = -1e-2 * margin  # the re-check's margin: far above 3x3 eigvalsh's error
    best: tuple[float, np.ndarray | None, float] = (0.0, None, math.inf)
    lo, hi = 0.0, max(-abscissa, 0.0)
    if hi > 0:
        P, chk = attempt(0.5 * hi)
        if P is not None and chk < need:
            lo, best = 0.5 * hi, (0.5 * hi, P, chk)
        else:
            hi = 0.5 * hi
            P, chk = attempt(0.0)
            if P is not None and chk < need:
                best = (0.0, P, chk)
        if best[1] is not None:
            while hi - lo > tolerance * hi and n_solves < max_solves:
                mid = 0.5 * (lo + hi)
                P, chk = attempt(mid)
                if P is not None and chk < need:
                    lo, best = mid, (mid, P, chk)
                else:
                    hi = mid
    alpha, P, chk = best
    reason = "" if P is not None else (
        f"no common P for rho in [{rho_min:.6g}, {rho_max:.6g}] (spectral abscissa over the "
        f"range {abscissa:.4g} 1/s)")
    return ModeDecay(certified=P is not None, alpha=alpha, P=P, abscissa=abscissa,
                     worst_check=chk, rho_min=rho_min, rho_max=rho_max, n_solves=n_solves,
                     reason=reason, elapsed_s=time.perf_counter() - t0)


# ============================================================================================
# The certificate of a problem file with a URDF arm
# ============================================================================================


def _mode_gains(spec: ProblemSpec) -> tuple[dict[str, Any] | None, str]:
    """The per-mode gains, or None and why the loop does not split into modes."""
    c, o, il = spec.controller, spec.observer, spec.ilc
    if il.form != "scaled":
        return None, ("the torque-form law acts through M_p^-1(q(t)) and couples the joints; "
                      "the mode analysis covers the scaled form u_l = M_n(q_r) w")
    if o.enabled and o.form != "A":
        return None, ("observer B's gain Y M_n^-1(q) does not commute with M_p^-1 M_n; the "
                      "mode analysis covers observer A and no observer")
    vectors = {"[controller].Kp": c.Kp, "[controller].Kd": c.Kd, "[ilc].kp": il.kp,
               "[ilc].kd": il.kd}
    if o.enabled:
        vectors["[observer].gain"] = o.gain
    for key, v in vectors.items():
        if len(set(v)) != 1:
            return None, (f"{key} = {list(v)} differs between joints; the loop splits into the "
                          "modes of M_p^-1 M_n only with the same gains on every joint")
    return {"Kp": float(c.Kp[0]), "Kd": float(c.Kd[0]), "kp": float(il.kp[0]),
            "kd": float(il.kd[0]),
            "observer_gain": float(o.gain[0]) if o.enabled else None}, ""


#: Default budget of boxes of each eigenvalue bound in ``rcopt verify`` (about 2 ms a box).
VERIFY_MAX_BOXES = 20_000


@dataclass(frozen=True, kw_only=True)
class BoxCertificate:
    """The certificate of a problem file whose ``[robot]`` is a URDF arm.

    The counterpart of :class:`rcopt.certificate.StabilityReport` for n joints: it has the same
    ``certified``, ``reasons``, ``scope``, ``scope_key``, ``coverage``, ``caveats``,
    :meth:`summary` and :meth:`verdict_line`, and writes its own verification files
    (:meth:`files`).

    Attributes
    ----------
    task : str
    scope_key : str
        ``"plant"``, ``"nominal"`` or ``"set"``.
    scope : str
        In words (:data:`rcopt.certificate.SCOPE_NAMES`).
    certified : bool
        Every part that decides the verdict is proven for the scope.
    reasons : tuple of str
        What is not certified, and why.
    coverage : tuple of (str, str)
        What each part covers.
    caveats : tuple of str
    rho : RhoRange or None
        The proven rho range over the joint box (None when the loop is not covered).
    decay : ModeDecay or None
    learning : dict
        The learning verdict: ``verdict``, ``certified``, ``reason``, ``bound``
        (:class:`rcopt.plant_ilc.SymbolBound` as a dict) and ``finite_horizon``.
    timings_s : dict
    parameters : dict
        What the certificate was computed for (URDF, links, plant, gains, h).
    box_label : str
        The joint box covered, in words (:attr:`JointBox.label`).
    """

    task: str
    scope_key: str
    scope: str
    certified: bool
    reasons: tuple[str, ...]
    coverage: tuple[tuple[str, str], ...]
    caveats: tuple[str, ...]
    rho: RhoRange | None = field(repr=False)
    decay: ModeDecay | None = field(repr=False)
    learning: dict[str, Any] = field(repr=False)
    timings_s: dict[str, float] = field(default_factory=dict)
    parameters: dict[str, Any] = field(default_factory=dict, repr=False)
    box_label: str = "its joint box"

    def verdict_line(self) -> str:
        """``CERTIFIED for <scope>`` (or NOT CERTIFIED), with what each part covers if less."""
        head = f"{'CERTIFIED' if self.certified else 'NOT CERTIFIED'} for {self.scope}"
        narrower = [f"the {p} {c}" for p, c in self.coverage
                    if c.startswith("only ") or c.startswith("not ")]
        return "; ".join([head, *narrower])

    def summary(self) -> str:
        """Lines for the terminal."""
        lines = [f"stability of {self.task or 'design'} ({self.scope}), URDF arm over "
                 f"{self.box_label}:"]
        r = self.rho
        if r is not None:
            lines.append(f"  {'joint box':<30} {r.box.describe()}")
            state = "proven" if r.proven else "NOT PROVEN"
            lines.append(
                f"  {'rho = eig(M_p^-1 M_n)':<30} [{r.rho_min:.6g}, {r.rho_max:.6g}] {state} "
                f"(attained [{r.attained_min:.6g}, {r.attained_max:.6g}]; {r.elapsed_s:.1f} s)")
            if not r.proven:
                lines.append(f"  {'':<30} {r.reason}")
        d = self.decay
        if d is not None:
            lines.append(
                f"  {'decay rate (every mode)':<30} "
                + (f"alpha = {d.alpha:.4g} 1/s (spectral abscissa {d.abscissa:.4g} 1/s)"
                   if d.certified else f"NOT CERTIFIED: {d.reason}"))
        le = self.learning
        if le:
            lines.append(f"  {'ILC, every mode':<30} {le['verdict']}: {le['reason']}")
            if le.get("attained_range"):
                lines.append(f"  {'if the range were proven':<30} {le['attained_range']}")
        lines += [f"  caveat: {c}" for c in self.caveats]
        lines.append(self.verdict_line())
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        """certificate.json's content (JSON-ready)."""
        import dataclasses

        return json_ready({
            "rcopt_certificate": "urdf-box-1",
            "task": self.task, "certified": self.certified, "scope": self.scope,
            "scope_key": self.scope_key, "verdict": self.verdict_line(),
            "coverage": [{"part": p, "covers": c} for p, c in self.coverage],
            "caveats": list(self.caveats), "reasons": list(self.reasons),
            "method": "urdf joint box: interval Taylor bounds with branch and bound "
                      "(rcopt.box_certificate, docs/stability.md section 7)",
            "rho": None if self.rho is None else self.rho.as_dict(),
            "decay": None if self.decay is None else dataclasses.asdict(self.decay),
            "learning": self.learning, "timings_s": self.timings_s,
            "parameters": self.parameters,
        })

    def markdown(self) -> str:
        """stability.md for a URDF arm."""
        lines = [f"# Stability certificate: {self.task}", "", f"**{self.verdict_line()}**", "",
                 "| part | covers |", "|---|---|"]
        lines += [f"| {p} | {c} |" for p, c in self.coverage]
        lines += ["", "```", self.summary(), "```", ""]
        if self.reasons:
            lines += ["Not certified:", ""] + [f"- {r}" for r in self.reasons] + [""]
        lines.append("Method and proof: docs/stability.md, section 7 (URDF arms).")
        return "\n".join(lines) + "\n"

    def files(self) -> dict[str, bytes]:
        """certificate.json and stability.md, as bytes."""
        text = json.dumps(self.as_dict(), indent=1, allow_nan=False) + "\n"
        return {"certificate.json": text.encode("utf-8"),
                "stability.md": self.markdown().encode("utf-8")}


def certify_urdf_problem(
    spec: ProblemSpec,
    *,
    scope: str,
    scope_name: str,
    margin: float,
    accuracy: float,
    max_boxes: int = VERIFY_MAX_BOXES,
    tolerance: float = 1e-3,
    setup: Any = None,
    box: JointBox | None = None,
) -> BoxCertificate:
    """Certify a problem file whose robot is a URDF arm, over the URDF's whole joint box (or
    the smaller ``box``).

    Parameters
    ----------
    spec : ProblemSpec
        With ``[robot].urdf``.
    scope : {"plant", "nominal", "set"}
        The plant of the file, the nominal model; ``"set"`` is not covered for URDF arms (the
        verdict says so).
    scope_name : str
        The scope in words (:data:`rcopt.certificate.SCOPE_NAMES`).
    margin, accuracy : float
        The learning law is certified only if the proven symbol bound is below
        ``1 - margin``; the bound is computed to ``accuracy`` (as
        :data:`rcopt.certificate.LEARNING_MARGIN` and ``LEARNING_ACCURACY``).
    max_boxes : int
        Budget of boxes of each eigenvalue bound.
    tolerance : float
        Relative gap aimed at between a proven bound and the attained extreme (widened in the
        steps of :data:`WIDENING` while the budget allows).
    setup : rcopt.trial.TrialSetup, optional
        The trial whose horizon (N = T / h) the finite-horizon lifted bound covers, with a
        Q-filter or delta >= 2 (default the file's duration); without either the symbol bound
        covers every horizon and ``setup`` is not used.
    box : JointBox, optional
        The box to cover instead of the URDF's (:func:`task_joint_box`); the scope then says
        which box it is, with its ranges: "<scope>, over the task's joint box (...) [ranges]".

    Returns
    -------
    BoxCertificate
    """
    from rcopt.problem import require_q_filter_resolved

    require_q_filter_resolved(spec, "rcopt.box_certificate.certify_urdf_problem")
    from rcopt.plant_ilc import symbol_bound

    LEARNING_MARGIN, LEARNING_ACCURACY = margin, accuracy  # noqa: N806  (the certificate's)

    t0 = time.perf_counter()
    reasons: list[str] = []
    caveats: list[str] = []
    timings: dict[str, float] = {}
    h = spec.simulation.sample_time_s
    il = spec.ilc
    delta = int(round(il.Delta_s / h))
    qf = il.q_filter_cutoff_hz
    gains, why = _mode_gains(spec)
    pl = spec.plant
    parameters: dict[str, Any] = {
        "urdf": str(spec.robot.urdf), "base_link": spec.robot.base_link,
        "tip_link": spec.robot.tip_link,
        "plant": {"mass_scale": pl.mass_scale, "payload_kg": pl.payload_kg,
                  "payload_offset_m": pl.payload_offset_m},
        "gains": gains, "sample_time_s": h, "delta": delta, "q_filter_cutoff_hz": qf,
        "learning_margin": LEARNING_MARGIN, "learning_accuracy": LEARNING_ACCURACY,
    }
    if spec.controller.torque_limit is not None:
        caveats.append("[controller].torque_limit is set: the certificate covers the "
                       "unsaturated loop only (the limit is not compared with the reference "
                       "for URDF arms)")
    if box is not None:
        scope_name = f"{scope_name}, over {box.label} [{box.describe()}]"
        parameters["joint_box"] = {"label": box.label, "active": list(box.active),
                                   "lower": list(box.domain_lo), "upper": list(box.domain_hi)}
    base = {"task": spec.task.name, "scope_key": scope, "scope": scope_name,
            "caveats": tuple(caveats), "parameters": parameters,
            "box_label": "its joint box" if box is None else box.label}
    if scope == "set":
        return BoxCertificate(
            **base, certified=False,
            reasons=("the set [uncertainty] is not covered for URDF arms: the box certificate "
                     "covers the nominal model and the plant of the file",),
            coverage=(("learning law", "not covered"), ("decay LMI", "not covered"),
                      ("ISS-gain LMIs", "not covered")),
            rho=None, decay=None, learning={}, timings_s={"total": time.perf_counter() - t0})
    if gains is None:
        return BoxCertificate(
            **base, certified=False, reasons=(f"not analysed: {why}",),
            coverage=(("learning law", "not analysed"), ("decay LMI", "not analysed"),
                      ("ISS-gain LMIs", "not covered for URDF arms")),
            rho=None, decay=None, learning={}, timings_s={"total": time.perf_counter() - t0})
    rr = rho_range(spec, scope=scope, tolerance=tolerance, max_boxes=max_boxes, box=box)
    timings["rho_range"] = rr.elapsed_s
    if not rr.proven:
        reasons.append(f"rho range over {rr.box.label} not proven: {rr.reason}")
    dec = mode_decay(rr.rho_min, rr.rho_max, Kp=gains["Kp"], Kd=gains["Kd"],
                     observer_gain=gains["observer_gain"])
    timings["decay_lmi"] = dec.elapsed_s
    if not dec.certified:
        reasons.append(f"decay LMI: {dec.reason}")
    bound = symbol_bound(
        **gains, sample_time_s=h, delta=delta, rho_min=rr.rho_min, rho_max=rr.rho_max,
        q_filter_cutoff_hz=qf, accuracy=LEARNING_ACCURACY, decide_at=1.0 - LEARNING_MARGIN,
    )
    timings["learning"] = bound.elapsed_s
    finite = qf is None and delta in (0, 1)
    thr = 1.0 - LEARNING_MARGIN
    below = bound.stable and bound.upper < thr
    where = (f"sup |Q(1 - z^delta H_rho)| <= {bound.upper:.6f} (attained {bound.lower:.6f} at "
             f"{bound.omega_rad_s:.4g} rad/s, rho = {bound.rho:.4f}) over rho in "
             f"[{rr.rho_min:.4f}, {rr.rho_max:.4f}]")
    cause = "a Q-filter" if qf is not None else f"delta = {delta}"
    lifted = None
    if below and not finite and rr.proven:
        # a Q-filter or delta >= 2: the symbol covers the bi-infinite operator only; the
        # finite-horizon lifted bound over the proven rho range decides (computed only here:
        # a symbol above the threshold, or a range not proven, is refused without it)
        from rcopt.plant_ilc_bound import lifted_plant_bound

        n = int(round((spec.duration_s if setup is None else setup.duration_s) / h))
        lifted = lifted_plant_bound(
            **gains, sample_time_s=h, delta=delta, n_samples=n, rho_min=rr.rho_min,
            rho_max=rr.rho_max, q_filter_cutoff_hz=qf, decide_at=thr)
        timings["learning_lifted"] = lifted.elapsed_s
    if not bound.stable:
        verdict, lreason = "not certified", f"the sampled loop is not stable for every rho; {where}"
    elif below and finite:
        verdict, lreason = "monotone", f"{where} < 1 - margin = {thr:g}"
    elif lifted is not None and lifted.decided:
        verdict = "monotone"
        lreason = (f"sup_rho ||Q(I - S_Delta H_rho)||_2 <= {lifted.upper:.6f} on the trial's "
                   f"{lifted.n_samples} samples (proven finite-horizon bound over rho in "
                   f"[{rr.rho_min:.4f}, {rr.rho_max:.4f}], {len(lifted.cells)} grid cell"
                   f"{'s' if len(lifted.cells) > 1 else ''}; attained {lifted.lower:.6f} at "
                   f"rho = {lifted.rho:.4f}) < 1 - margin = {thr:g}; with {cause} the symbol "
                   f"bound alone covers the bi-infinite operator only; symbol: {where}")
    elif lifted is not None:
        verdict = "not certified"
        lreason = (f"with {cause} the finite-horizon lifted bound does not prove monotone "
                   f"learning: {lifted.reason}; symbol: {where}")
    elif below:
        verdict = "monotone (long-horizon symbol only)"
        lreason = (f"{where} < 1 - margin = {thr:g}, but with {cause} the bound covers the "
                   "bi-infinite operator, not the horizon's end rows (the finite-horizon "
                   "lifted bound needs a proven rho range)")
    else:
        verdict, lreason = "not certified", f"{where} >= 1 - margin = {thr:g}"
    lcert = below and (finite or (lifted is not None and lifted.decided)) and rr.proven
    attained_note = ""
    if not rr.proven:
        # would a tighter proof of the range help? the symbol over the range actually attained
        att = symbol_bound(
            **gains, sample_time_s=h, delta=delta, rho_min=rr.attained_min,
            rho_max=rr.attained_max, q_filter_cutoff_hz=qf, accuracy=LEARNING_ACCURACY,
            decide_at=1.0 - LEARNING_MARGIN,
        )
        timings["learning_attained_range"] = att.elapsed_s
        dec_att = mode_decay(rr.attained_min, rr.attained_max, Kp=gains["Kp"], Kd=gains["Kd"],
                             observer_gain=gains["observer_gain"])
        attained_note = (
            f"over the attained range [{rr.attained_min:.4f}, {rr.attained_max:.4f}] alone, the "
            f"learning symbol reaches {att.lower:.6f} at rho = {att.rho:.4f} "
            + ("(so a tighter proof of the range cannot certify the learning law)"
               if att.lower >= 1.0 - LEARNING_MARGIN else
               f"(bound {att.upper:.6f}: a tighter proof of the range might)")
            + f", and the decay LMI gives alpha = {dec_att.alpha:.4g} 1/s"
        )
        reasons.append(f"what a closed proof of the range would give: {attained_note}")
    if not lcert:
        text = lreason if rr.proven else f"{lreason} (and the rho range is not proven)"
        reasons.append(f"learning law: {verdict}: {text}")
    import dataclasses

    learning = {"verdict": verdict, "certified": lcert, "reason": lreason,
                "attained_range": attained_note,
                "finite_horizon": finite, "bound": dataclasses.asdict(bound),
                "lifted": None if lifted is None else dataclasses.asdict(lifted)}
    what = "nominal model" if scope == "nominal" else "plant of the file"
    box_words = ("over the URDF's joint box" if box is None else "over the task's joint box"
                 ) + ", configuration frozen"
    coverage = (
        ("learning law", f"{what} {box_words} (proven symbol bound per mode of M_p^-1 M_n"
         + ("" if lifted is None else ", and of its lifted operator on the trial's horizon")
         + ")" if lcert else f"not certified for the {what}"),
        ("decay LMI", f"{what} {box_words} (one mode Lyapunov matrix, V = sum P_ab x_a^T "
         "M_n(q) x_b)" if dec.certified and rr.proven else f"not certified for the {what}"),
        ("ISS-gain LMIs", "not covered for URDF arms"),
    )
    timings["total"] = time.perf_counter() - t0
    return BoxCertificate(
        **base, certified=not reasons, reasons=tuple(reasons), coverage=coverage, rho=rr,
        decay=dec, learning=learning, timings_s=timings,
    )
