r"""Serial arms read from a URDF file: spatial rigid-body dynamics as CasADi SX expressions.

The URDF is parsed by ``urdf_parser_py`` (the ROS parser, PyPI package ``urdfdom-py``); the chain
from ``base_link`` to ``tip_link`` becomes a list of moving bodies, one per revolute or continuous
joint, with every link hanging from a body by fixed joints merged into it. The dynamics are the
recursive algorithms of Featherstone [2] written out in SX, in each body's own frame:

- recursive Newton-Euler (RNEA, [2] Table 5.1) for the inverse dynamics, ``g`` and ``C dq``,
- the composite-rigid-body algorithm (CRBA, [2] Table 6.2) for ``M``,
- an LDL^T factorisation of ``M`` for the forward dynamics and ``Minv``,
- the Coriolis matrix from the Christoffel symbols of ``M``, as the planar arm does, so that
  :math:`\dot M - 2C` is skew-symmetric.

Each body frame is turned so that its joint axis is its z-axis (the turn is constant and folded
into the parent's joint placement, the inertia and the next placement); a joint then rotates by
``Rz(q)``, whose cosine and sine are the only joint-dependent numbers of a step. Rotation entries
within 1e-14 of 0 or +-1 are rounded to that value, so that an ``rpy`` of pi/2 (cos = 6e-17) leaves
exact zeros the SX graph can drop; this changes the model by less than 1e-14 relative.

Moving base ([1] Eq. (6), exact form; docs/formulation.md §1c): the base link turns about a fixed
axis ``pitch_axis`` of the base frame by ``theta0(t)`` and its origin accelerates by
``ddx_b`` along ``horizontal_axis`` and ``ddz_b`` against gravity. The pitch enters RNEA as the
velocity ``pitch_axis * dtheta0`` and acceleration ``pitch_axis * ddtheta0`` of the root; the
translational acceleration is folded into gravity (the root's spatial acceleration is
``R0^T (a_b - g)``, exact for a translation by Einstein's equivalence). Folding the pitch into a
rotated gravity alone would drop its velocity and acceleration terms.

References
----------
[2] R. Featherstone, *Rigid Body Dynamics Algorithms*, Springer, 2008.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np

from rcopt._validation import check_vector
from rcopt.dynamics import BASE_INPUTS
from rcopt.errors import InputError
from rcopt.friction import JointFriction, friction_torque

__all__ = ["JointLimits", "UrdfArm", "UrdfLinkError", "urdf_arm", "urdf_joint_limits"]

_MOVABLE = ("revolute", "continuous")
_SNAP = 1e-14


class UrdfLinkError(InputError):
    """A ``base_link`` or ``tip_link`` the URDF does not have where it is needed.

    The message is complete; :attr:`key`, :attr:`value` and :attr:`expected` let a problem file
    name its own key (``[robot].tip_link``) rather than the file's.
    """

    def __init__(self, message: str, *, key: str, value: str, expected: str) -> None:
        super().__init__(message)
        self.key, self.value, self.expected = key, value, expected


def _link_error(name: str, key: str, value: str, what: str, known: Sequence[str]) -> UrdfLinkError:
    """``key = value`` is not ``what``: the links there are, and the nearest one by spelling."""
    import difflib

    close = difflib.get_close_matches(value, list(known), n=1, cutoff=0.5)
    hint = f" (the nearest by spelling: {close[0]!r})" if close else ""
    choice = f"one of {list(known)}{hint}" if known else "there is none"
    return UrdfLinkError(
        f"{name}: {key} = {value!r} is not {what}; expected {choice}.",
        key=key, value=value, expected=f"{what}: {choice}",
    )


@dataclass(frozen=True, kw_only=True)
class JointLimits:
    """Joint limits of a URDF arm, one entry per actuated joint, in chain order."""

    names: tuple[str, ...]
    """Joint names as in the URDF."""
    lower: tuple[float, ...]
    """Lower position limit, rad (``-inf`` for a continuous joint)."""
    upper: tuple[float, ...]
    """Upper position limit, rad (``inf`` for a continuous joint)."""
    velocity: tuple[float, ...]
    """Velocity limit, rad/s (``inf`` where the URDF gives none)."""
    effort: tuple[float, ...]
    """Effort (torque) limit, N m (``inf`` where the URDF gives none)."""


@dataclass(frozen=True)
class _Body:
    """One moving body of the chain, in its joint frame (joint axis = z).

    The body's frame sits at ``p`` of its parent's frame, turned by ``E Rz(q)``. ``mass``, ``h``
    (mass times centre of mass) and ``Ibar`` (rotational inertia about the frame origin) include
    every link fixed to the body.
    """

    joint: str
    E: np.ndarray
    p: np.ndarray
    mass: float
    h: np.ndarray
    Ibar: np.ndarray


@dataclass(frozen=True, kw_only=True)
class _Chain:
    bodies: tuple[_Body, ...]
    tip_R: np.ndarray
    tip_p: np.ndarray
    limits: JointLimits
    base_link: str
    tip_link: str


@dataclass(frozen=True)
class UrdfArm:
    """Dynamics of a serial arm read from a URDF, as named :class:`casadi.Function` objects.

    Build it with :func:`urdf_arm`. It has every function of :class:`rcopt.robot.RobotModel`
    (so every stage takes it as it takes :class:`rcopt.dynamics.PlanarArm`); positions are 3-D,
    in the base link's frame.

    Attributes
    ----------
    path : str
        The URDF file read.
    base_link, tip_link : str
        The chain's ends.
    limits : JointLimits
        Position, velocity and effort limits from the URDF.
    gravity : tuple of float
        Gravitational acceleration in the base frame, m/s^2.
    M, C, g, f, Mdot, Minv, inverse_dynamics, forward_dynamics : casadi.Function
        As in :class:`rcopt.robot.RobotModel`.
    G_base : casadi.Function ``G_base(q, theta0, a) -> G``
        Generalised gravity torque for base pitch ``theta0`` and effective acceleration
        ``a = a_b - gravity`` of the base origin (base frame before the pitch), shape (3,).
    inverse_dynamics_base : casadi.Function ``inverse_dynamics_base(q, dq, ddq, base) -> tau``
        Exact moving-base inverse dynamics, ``base`` as in :data:`rcopt.dynamics.BASE_INPUTS`.
    forward_dynamics_base : casadi.Function ``forward_dynamics_base(q, dq, tau, base) -> ddq``
        Exact moving-base forward dynamics.
    energy : casadi.Function ``energy(q, dq) -> (T, V)``
        Kinetic and potential energy on the fixed base, J.
    joint_positions : casadi.Function ``joint_positions(q) -> P``
        Origins of the joint frames and the tool tip, shape (3, n + 1), m.
    tip : casadi.Function ``tip(q) -> p``
        Tool-tip position (origin of ``tip_link``), shape (3,), m.
    tip_rotation : casadi.Function ``tip_rotation(q) -> R``
        Orientation of ``tip_link`` in the base frame, shape (3, 3).
    tip_jacobian : casadi.Function ``tip_jacobian(q) -> J``
        Jacobian of ``tip``, shape (3, n).
    tool_jacobian : casadi.Function ``tool_jacobian(q) -> J``
        Geometric Jacobian of the tool, shape (6, n): rows 0-2 the tip's linear velocity, rows
        3-5 its angular velocity, both in the base frame.
    """

    path: str
    base_link: str
    tip_link: str
    limits: JointLimits
    gravity: tuple[float, float, float]
    M: ca.Function = field(repr=False)
    C: ca.Function = field(repr=False)
    g: ca.Function = field(repr=False)
    f: ca.Function = field(repr=False)
    Mdot: ca.Function = field(repr=False)
    Minv: ca.Function = field(repr=False)
    inverse_dynamics: ca.Function = field(repr=False)
    forward_dynamics: ca.Function = field(repr=False)
    G_base: ca.Function = field(repr=False)
    inverse_dynamics_base: ca.Function = field(repr=False)
    forward_dynamics_base: ca.Function = field(repr=False)
    energy: ca.Function = field(repr=False)
    joint_positions: ca.Function = field(repr=False)
    tip: ca.Function = field(repr=False)
    tip_rotation: ca.Function = field(repr=False)
    tip_jacobian: ca.Function = field(repr=False)
    tool_jacobian: ca.Function = field(repr=False)

    @property
    def n_joints(self) -> int:
        """Number of actuated joints."""
        return len(self.limits.names)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the actuated joints, base to tip."""
        return self.limits.names

    def functions(self) -> dict[str, ca.Function]:
        """All named functions of the arm, by name (for code generation)."""
        names = (
            "M C g f Mdot Minv inverse_dynamics forward_dynamics G_base inverse_dynamics_base "
            "forward_dynamics_base energy joint_positions tip tip_rotation tip_jacobian "
            "tool_jacobian"
        ).split()
        return {name: getattr(self, name) for name in names}


# --------------------------------------------------------------------------------------------
# Reading the URDF
# --------------------------------------------------------------------------------------------


def _snap(R: np.ndarray) -> np.ndarray:
    R = np.array(R, dtype=float)
    for v in (0.0, 1.0, -1.0):
        R[np.abs(R - v) < _SNAP] = v
    return R


def _rpy(rpy: Sequence[float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return _snap(Rz @ Ry @ Rx)


def _pose(origin: object) -> tuple[np.ndarray, np.ndarray]:
    if origin is None:
        return np.eye(3), np.zeros(3)
    xyz = getattr(origin, "xyz", None) or [0.0, 0.0, 0.0]
    rpy = getattr(origin, "rpy", None) or [0.0, 0.0, 0.0]
    return _rpy(rpy), np.array(xyz, dtype=float)


def _axis_frame(axis: np.ndarray) -> np.ndarray:
    """A rotation Ra with Ra e_z = axis (exact signed permutations for the coordinate axes)."""
    for k in range(3):
        if abs(axis[k]) == 1.0 and np.count_nonzero(axis) == 1:
            s = float(np.sign(axis[k]))
            if k == 2:
                return np.diag([1.0, s, s])
            if k == 0:  # Ry(s pi/2)
                return np.array([[0.0, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, 0.0]])
            return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, s], [0.0, -s, 0.0]])  # Rx(-s pi/2)
    z = axis
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def _link_inertia(
    link: object, R: np.ndarray, p: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, mass * com, inertia about the origin) of a URDF link, in a frame where the link's
    frame sits at ``p`` turned by ``R``."""
    inertial = getattr(link, "inertial", None)
    if inertial is None or not inertial.mass:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    m = float(inertial.mass)
    Ri, pi = _pose(inertial.origin)
    I_in = np.zeros((3, 3))
    if inertial.inertia is not None:
        I_in = np.asarray(inertial.inertia.to_matrix(), dtype=float)
    Rc = R @ Ri
    c = R @ pi + p
    Ic = Rc @ I_in @ Rc.T
    Ibar = Ic + m * (c @ c * np.eye(3) - np.outer(c, c))
    return m, m * c, Ibar


def _parse(path: str | os.PathLike[str], base_link: str | None, tip_link: str | None) -> _Chain:
    try:
        from urdf_parser_py import xml_reflection
        from urdf_parser_py.urdf import URDF
    except ModuleNotFoundError as err:
        raise ModuleNotFoundError(
            "rcopt.urdf_arm reads URDF files with urdf_parser_py, which is not installed; "
            "install it with: pip install urdfdom-py"
        ) from err

    name = str(path)
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise InputError(f"{name}: cannot read the URDF file ({err.strerror}).") from err
    warnings: list[str] = []
    previous = xml_reflection.core.on_error
    xml_reflection.core.on_error = warnings.append
    try:
        robot = URDF.from_xml_string(text.encode())
    except Exception as err:  # the parser raises ParseError, AssertionError, lxml errors, ...
        raise InputError(f"{name}: not a valid URDF ({err}).") from err
    finally:
        xml_reflection.core.on_error = previous

    links = {lk.name: lk for lk in robot.links}
    parent_of: dict[str, object] = {}
    for j in robot.joints:
        for role, lk in (("parent", j.parent), ("child", j.child)):
            if lk not in links:
                raise InputError(
                    f"{name}: joint {j.name!r} has {role} link {lk!r}, which the file does not "
                    "define; expected one of its <link> names."
                )
        if j.child in parent_of:
            raise InputError(
                f"{name}: link {j.child!r} is the child of joints {parent_of[j.child].name!r} and "
                f"{j.name!r}; expected a tree (one parent joint per link, no closed loops)."
            )
        parent_of[j.child] = j
    children: dict[str, list[object]] = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j)

    if base_link is None:
        roots = [lk for lk in links if lk not in parent_of]
        if len(roots) != 1:
            raise InputError(f"{name}: {len(roots)} root links {roots}; expected one.")
        base_link = roots[0]
    elif base_link not in links:
        raise _link_error(name, "base_link", base_link, f"a link of {name}", sorted(links))

    def movable_count(link: str) -> int:
        n = 0
        while link != base_link:
            j = parent_of[link]
            n += j.type != "fixed"
            link = j.parent
        return n

    def descendants(link: str) -> list[str]:
        out, stack = [], [link]
        while stack:
            lk = stack.pop()
            out.append(lk)
            stack.extend(j.child for j in children.get(lk, []))
        return out

    below = descendants(base_link)
    if tip_link is None:
        leaves = [lk for lk in below if not children.get(lk)]
        counts = {lk: movable_count(lk) for lk in leaves}
        best = max(counts.values())
        tips = sorted(lk for lk, c in counts.items() if c == best)
        if len(tips) != 1:
            raise InputError(
                f"{name}: several tip links end a chain of {best} joints from {base_link!r}: "
                f"{tips}; pass tip_link to choose one."
            )
        tip_link = tips[0]
    elif tip_link not in links:
        raise _link_error(name, "tip_link", tip_link, f"a link of {name}", sorted(links))
    elif tip_link not in below:
        raise _link_error(
            name, "tip_link", tip_link, f"a link below base_link = {base_link!r} in {name}",
            sorted(lk for lk in below if lk != base_link),
        )

    chain_joints = []
    lk = tip_link
    while lk != base_link:
        j = parent_of[lk]
        chain_joints.append(j)
        lk = j.parent
    chain_joints.reverse()
    on_chain = {base_link} | {j.child for j in chain_joints}

    for j in chain_joints:
        if j.type not in _MOVABLE + ("fixed",):
            raise InputError(
                f"{name}: joint {j.name!r} is {j.type}; expected revolute, continuous or fixed "
                "(rcopt models serial arms of revolute joints)."
            )
        if j.mimic is not None:
            raise InputError(
                f"{name}: joint {j.name!r} mimics {j.mimic.joint!r}; expected independent "
                "joints (mimic joints are not supported)."
            )

    def fixed_subtree(link: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """Links fixed to ``link`` off the chain, with their poses in ``link``'s frame."""
        out = []
        for j in children.get(link, []):
            if j.child in on_chain:
                continue
            if j.type != "fixed" and link == tip_link:
                raise InputError(
                    f"{name}: joint {j.name!r} ({j.type}) moves links below tip_link = "
                    f"{tip_link!r}; expected only fixed joints below the tip (choose the "
                    "chain's last link, or a link fixed to it, as tip_link)."
                )
            if j.type != "fixed":
                raise InputError(
                    f"{name}: joint {j.name!r} ({j.type}) branches off the chain "
                    f"{base_link!r} -> {tip_link!r} at link {link!r}; expected a serial chain "
                    "(pass tip_link, or make the branch's joints fixed)."
                )
            R, p = _pose(j.origin)
            out.append((j.child, R, p))
            for sub, Rs, ps in fixed_subtree(j.child):
                out.append((sub, R @ Rs, R @ ps + p))
        return out

    bodies: list[dict] = []
    limits: dict[str, list] = {k: [] for k in ("names", "lower", "upper", "velocity", "effort")}
    # T_acc: pose of the current URDF link frame in the current body frame (base: identity).
    R_acc, p_acc = np.eye(3), np.zeros(3)

    def add_link(body: dict | None, link: str, R: np.ndarray, p: np.ndarray) -> None:
        if body is None:  # fixed to the base: does not move
            return
        for lk_name, Rl, pl in [(link, np.eye(3), np.zeros(3))] + fixed_subtree(link):
            m, h, Ibar = _link_inertia(links[lk_name], R @ Rl, R @ pl + p)
            body["mass"] += m
            body["h"] = body["h"] + h
            body["Ibar"] = body["Ibar"] + Ibar

    current: dict | None = None
    for j in chain_joints:
        Ro, po = _pose(j.origin)
        R_j, p_j = R_acc @ Ro, R_acc @ po + p_acc
        if j.type == "fixed":
            R_acc, p_acc = R_j, p_j
            add_link(current, j.child, R_acc, p_acc)
            continue
        axis = np.array(j.axis if j.axis is not None else [1.0, 0.0, 0.0], dtype=float)
        norm = np.linalg.norm(axis)
        if not np.isfinite(norm) or norm == 0:
            raise InputError(
                f"{name}: joint {j.name!r} has axis {axis.tolist()}; expected a nonzero vector."
            )
        Ra = _axis_frame(axis / norm)
        current = {
            "joint": j.name,
            "E": _snap(R_j @ Ra),
            "p": p_j,
            "mass": 0.0,
            "h": np.zeros(3),
            "Ibar": np.zeros((3, 3)),
        }
        bodies.append(current)
        R_acc, p_acc = Ra.T, np.zeros(3)
        add_link(current, j.child, R_acc, p_acc)
        lim = j.limit
        if j.type == "revolute" and lim is None:
            raise InputError(
                f"{name}: revolute joint {j.name!r} has no <limit>; expected lower, upper, "
                "effort and velocity (use type continuous for an unlimited joint)."
            )
        limits["names"].append(j.name)
        revolute = j.type == "revolute"
        limits["lower"].append(float(lim.lower or 0.0) if revolute else -np.inf)
        limits["upper"].append(float(lim.upper or 0.0) if revolute else np.inf)
        velocity = getattr(lim, "velocity", None) if lim is not None else None
        effort = getattr(lim, "effort", None) if lim is not None else None
        limits["velocity"].append(float(velocity) if velocity else np.inf)
        limits["effort"].append(float(effort) if effort else np.inf)
        if revolute and not limits["lower"][-1] <= limits["upper"][-1]:
            raise InputError(
                f"{name}: joint {j.name!r} has lower = {limits['lower'][-1]!r} > upper = "
                f"{limits['upper'][-1]!r}; expected lower <= upper."
            )

    if not bodies:
        raise InputError(
            f"{name}: the chain {base_link!r} -> {tip_link!r} has no revolute or continuous "
            "joint; expected at least one."
        )
    for b in bodies:
        # The last joint needs inertia about its own axis, or M(q) is singular.
        if b["Ibar"][2, 2] <= 0 and b is bodies[-1]:
            raise InputError(
                f"{name}: the links moved by joint {b['joint']!r} have no inertia about its "
                "axis; expected a positive <inertia> (otherwise M(q) is singular)."
            )
    return _Chain(
        bodies=tuple(
            _Body(joint=b["joint"], E=b["E"], p=b["p"], mass=b["mass"], h=b["h"], Ibar=b["Ibar"])
            for b in bodies
        ),
        tip_R=_snap(R_acc),
        tip_p=p_acc,
        limits=JointLimits(**{k: tuple(v) for k, v in limits.items()}),
        base_link=base_link,
        tip_link=tip_link,
    )


# --------------------------------------------------------------------------------------------
# Spatial algorithms ([2]) on 3-vectors, in body coordinates
# --------------------------------------------------------------------------------------------


def _rz_t(c: ca.SX, s: ca.SX, u: ca.SX) -> ca.SX:
    """Rz(q)^T u."""
    return ca.vertcat(c * u[0] + s * u[1], c * u[1] - s * u[0], u[2])


def _rz(c: ca.SX, s: ca.SX, u: ca.SX) -> ca.SX:
    """Rz(q) u."""
    return ca.vertcat(c * u[0] - s * u[1], s * u[0] + c * u[1], u[2])


def _mul(A: np.ndarray, u: ca.SX) -> ca.SX:
    """A u for a constant matrix A, dropping zero entries and unit factors."""
    rows = []
    for i in range(A.shape[0]):
        acc = None
        for k in range(A.shape[1]):
            a = A[i, k]
            if a == 0:
                continue
            term = u[k] if a == 1 else (-u[k] if a == -1 else a * u[k])
            acc = term if acc is None else acc + term
        rows.append(0 if acc is None else acc)
    return ca.vertcat(*rows)


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.vertcat(
        a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
    )


def _cross_z(a: ca.SX, s: ca.SX) -> ca.SX:
    """a x (e_z s)."""
    return ca.vertcat(a[1] * s, -a[0] * s, 0)


def _sx(v: np.ndarray) -> ca.SX:
    return ca.SX(ca.DM(np.asarray(v, dtype=float)))


def _rnea(
    bodies: Sequence[_Body],
    cs: Sequence[tuple[ca.SX, ca.SX]],
    dq: ca.SX | None,
    ddq: ca.SX | None,
    w0: ca.SX,
    dw0: ca.SX,
    a0: ca.SX,
) -> ca.SX:
    """Joint torques of the chain ([2] Table 5.1), the base moving with angular velocity ``w0``,
    angular acceleration ``dw0`` and linear (spatial) acceleration ``a0`` minus gravity, all in
    base coordinates. ``dq`` or ``ddq`` None stands for zero."""
    n = len(bodies)
    w, v, aw, av = w0, ca.SX.zeros(3), dw0, a0
    forces = []
    for i, b in enumerate(bodies):
        c, s = cs[i]
        # motion to the joint frame: E^T, then the shift by p, then Rz(q)^T
        w_j = _mul(b.E.T, w)
        v_j = _mul(b.E.T, v + _cross(w, _sx(b.p))) if np.any(b.p) else _mul(b.E.T, v)
        aw_j = _mul(b.E.T, aw)
        av_j = _mul(b.E.T, av + _cross(aw, _sx(b.p))) if np.any(b.p) else _mul(b.E.T, av)
        w = _rz_t(c, s, w_j)
        v = _rz_t(c, s, v_j)
        aw = _rz_t(c, s, aw_j)
        av = _rz_t(c, s, av_j)
        if dq is not None:
            w = w + ca.vertcat(0, 0, dq[i])
            aw = aw + _cross_z(w, dq[i])
            av = av + _cross_z(v, dq[i])
        if ddq is not None:
            aw = aw + ca.vertcat(0, 0, ddq[i])
        m, h, Ib = b.mass, _sx(b.h), b.Ibar
        # f = I a + v x* I v, with I v = (Ibar w + h x v, m v - h x w)
        hv = m * v + _cross(w, h)
        hw = _mul(Ib, w) + _cross(h, v)
        n_f = _mul(Ib, aw) + _cross(h, av) + _cross(w, hw) + _cross(v, hv)
        f_f = m * av + _cross(aw, h) + _cross(w, hv)
        forces.append([n_f, f_f])
    tau = [None] * n
    for i in range(n - 1, -1, -1):
        b = bodies[i]
        n_f, f_f = forces[i]
        tau[i] = n_f[2]
        if i > 0:
            c, s = cs[i]
            f_p = _mul(b.E, _rz(c, s, f_f))
            n_p = _mul(b.E, _rz(c, s, n_f))
            if np.any(b.p):
                n_p = n_p + _cross(_sx(b.p), f_p)
            forces[i - 1][0] = forces[i - 1][0] + n_p
            forces[i - 1][1] = forces[i - 1][1] + f_p
    return ca.vertcat(*tau)


def _sym3(A: ca.SX) -> ca.SX:
    """The symmetric part written once (upper triangle mirrored), so CSE finds one node each."""
    out = ca.SX.zeros(3, 3)
    for i in range(3):
        for j in range(i, 3):
            out[i, j] = A[i, j]
            out[j, i] = A[i, j]
    return out


def _crba(bodies: Sequence[_Body], cs: Sequence[tuple[ca.SX, ca.SX]]) -> ca.SX:
    """Joint-space inertia matrix ([2] Table 6.2) from composite inertias (m, h, Ibar)."""
    n = len(bodies)
    mc = [b.mass for b in bodies]
    hc = [_sx(b.h) for b in bodies]
    Ic = [_sx(b.Ibar) for b in bodies]
    for i in range(n - 1, 0, -1):
        b = bodies[i]
        c, s = cs[i]
        # composite of body i in the parent's frame: R = E Rz(q), shift by p
        hR = _mul(b.E, _rz(c, s, hc[i]))
        Rz = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
        I1 = _sym3(ca.mtimes(ca.mtimes(Rz, Ic[i]), Rz.T))
        IR = _sym3(ca.mtimes(ca.mtimes(_sx(b.E), I1), _sx(b.E.T)))
        if np.any(b.p):
            p = _sx(b.p)
            m = mc[i]
            IR = _sym3(
                IR
                + (2 * ca.dot(p, hR) + m * float(b.p @ b.p)) * ca.SX.eye(3)
                - ca.mtimes(hR, p.T)
                - ca.mtimes(p, hR.T)
                - m * _sx(np.outer(b.p, b.p))
            )
            hR = hR + m * p
        mc[i - 1] = mc[i - 1] + mc[i]
        hc[i - 1] = hc[i - 1] + hR
        Ic[i - 1] = Ic[i - 1] + IR
    M = ca.SX.zeros(n, n)
    for i in range(n):
        # F = Ic_i S_i (S = e_z rotation): n = Ibar e_z, f = e_z x h
        n_f = Ic[i][:, 2]
        f_f = ca.vertcat(-hc[i][1], hc[i][0], 0)
        M[i, i] = n_f[2]
        for j in range(i, 0, -1):
            b = bodies[j]
            c, s = cs[j]
            f_p = _mul(b.E, _rz(c, s, f_f))
            n_p = _mul(b.E, _rz(c, s, n_f))
            if np.any(b.p):
                n_p = n_p + _cross(_sx(b.p), f_p)
            n_f, f_f = n_p, f_p
            M[i, j - 1] = n_f[2]
            M[j - 1, i] = n_f[2]
    return M


def _ldl_solve(M: ca.SX, B: ca.SX) -> ca.SX:
    """M^-1 B by M = L D L^T (no pivoting: M is symmetric positive definite)."""
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * D[k]
        D[j] = d
        for i in range(j + 1, n):
            v = M[i, j]
            for k in range(j):
                v = v - L[i][k] * L[j][k] * D[k]
            L[i][j] = v / d
    cols = []
    for col in range(B.shape[1]):
        y = [None] * n
        for i in range(n):
            v = B[i, col]
            for k in range(i):
                v = v - L[i][k] * y[k]
            y[i] = v
        x = [None] * n
        for i in range(n - 1, -1, -1):
            v = y[i] / D[i]
            for k in range(i + 1, n):
                v = v - L[k][i] * x[k]
            x[i] = v
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


def _christoffel(M: ca.SX, q: ca.SX, dq: ca.SX) -> ca.SX:
    """C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) dq_i (Christoffel symbols)."""
    n = q.shape[0]
    dM = [ca.jacobian(M, q[i]).reshape((n, n)) for i in range(n)]
    C = ca.SX.zeros(n, n)
    for k in range(n):
        for j in range(n):
            s = 0
            for i in range(n):
                s += 0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * dq[i]
            C[k, j] = s
    return C


def _rodrigues_t(k: np.ndarray, theta: ca.SX, u: ca.SX) -> ca.SX:
    """R(k, theta)^T u = R(k, -theta) u."""
    c, s = ca.cos(theta), ca.sin(theta)
    ks = _sx(k)
    return u * c - s * _cross(ks, u) + (1 - c) * ca.dot(ks, u) * ks


def _unit(name: str, value: Sequence[float]) -> np.ndarray:
    v = check_vector(name, value, size=3)
    norm = float(np.linalg.norm(v))
    if norm == 0:
        raise InputError(f"{name} = {v.tolist()}; expected a nonzero 3-vector.")
    return v / norm


def urdf_joint_limits(
    path: str | os.PathLike[str], base_link: str | None = None, tip_link: str | None = None
) -> JointLimits:
    """The actuated joints of the chain ``base_link`` -> ``tip_link`` and their limits.

    Reads the URDF as :func:`urdf_arm` does, without building any dynamics (cheap, for
    validating a problem file).
    """
    return _parse(path, base_link, tip_link).limits


def _with_payload(
    chain: _Chain,
    mass_scale: Sequence[float] | None,
    payload_mass: float,
    payload_offset: Sequence[float],
) -> _Chain:
    """The chain with each body's mass scaled and a point mass fixed to the tool."""
    n = len(chain.bodies)
    scale = (
        np.ones(n)
        if mass_scale is None
        else check_vector("mass_scale", mass_scale, size=n, positive=True)
    )
    m_p = float(payload_mass)
    if not (np.isfinite(m_p) and m_p >= 0):
        raise InputError(f"payload_mass = {payload_mass!r}; expected a mass >= 0 in kg.")
    offset = check_vector("payload_offset", payload_offset, size=3)
    bodies = [
        replace(b, mass=s * b.mass, h=s * b.h, Ibar=s * b.Ibar)
        for b, s in zip(chain.bodies, scale, strict=True)
    ]
    if m_p > 0:
        # The payload at c in the last body's frame: m c to the first moment, and the
        # parallel-axis term m (|c|^2 I - c c^T) to the inertia about the frame origin.
        c = chain.tip_p + chain.tip_R @ offset
        b = bodies[-1]
        bodies[-1] = replace(
            b,
            mass=b.mass + m_p,
            h=b.h + m_p * c,
            Ibar=b.Ibar + m_p * (np.dot(c, c) * np.eye(3) - np.outer(c, c)),
        )
    return replace(chain, bodies=tuple(bodies))


def urdf_arm(
    path: str | os.PathLike[str],
    base_link: str | None = None,
    tip_link: str | None = None,
    gravity: Sequence[float] = (0.0, 0.0, -9.81),
    *,
    pitch_axis: Sequence[float] = (0.0, 1.0, 0.0),
    horizontal_axis: Sequence[float] = (1.0, 0.0, 0.0),
    friction: Sequence[JointFriction] | None = None,
    mass_scale: Sequence[float] | None = None,
    payload_mass: float = 0.0,
    payload_offset: Sequence[float] = (0.0, 0.0, 0.0),
    cse: bool = True,
) -> UrdfArm:
    r"""Read a serial arm from a URDF file and build its dynamics as named CasADi SX Functions.

    Parameters
    ----------
    path : path-like
        The URDF file.
    base_link : str, optional
        Link the arm stands on (its frame is the base frame). Default: the file's root link.
    tip_link : str, optional
        Link whose origin is the tool tip. Default: the leaf link that ends the longest chain of
        moving joints from ``base_link`` (an error when several do).
    gravity : array_like, shape (3,)
        Gravitational acceleration in the base frame, m/s^2.
    pitch_axis : array_like, shape (3,)
        Axis of the base pitch ``theta0`` in the base frame (right-hand rule), through the
        base origin.
    horizontal_axis : array_like, shape (3,)
        Direction of the base's horizontal acceleration ``ddx_b`` (``ddz_b`` acts against
        gravity).
    friction : sequence of JointFriction, optional
        Joint friction, one per actuated joint; it enters ``f`` and the dynamics. The URDF's
        ``<dynamics>`` elements are not read.
    mass_scale : array_like, shape (n_joints,), optional
        Factor on the mass of the links each joint moves (its mass, first moment and inertia
        scale together: the same shapes, denser), e.g. a plant 10 % heavier than its URDF.
    payload_mass : float
        Point mass fixed to the tool (``tip_link``), kg.
    payload_offset : array_like, shape (3,)
        Position of the payload in the ``tip_link`` frame, m.
    cse : bool
        Merge common subexpressions (``casadi.cse``) before building the Functions.

    Returns
    -------
    UrdfArm
        The named functions (see :class:`UrdfArm`).

    Notes
    -----
    .. math::

        M(q)\ddot q + C(q, \dot q)\dot q + g(q) + f(\dot q) = \tau

    with ``M`` from the composite-rigid-body algorithm and ``C dq + g`` from recursive
    Newton-Euler ([2] Tables 5.1 and 6.2); see the module docstring for the moving base.

    Examples
    --------
    A robot file shipped with rcopt (package data, ``rcopt/problems/robots/``):

    >>> from rcopt.problem import problems_dir
    >>> arm = urdf_arm(problems_dir() / "robots" / "ur5.urdf")
    >>> arm.n_joints, arm.tip_link
    (6, 'tool0')
    >>> arm.limits.effort
    (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
    """
    chain = _with_payload(
        _parse(path, base_link, tip_link), mass_scale, payload_mass, payload_offset
    )
    g_vec = check_vector("gravity", gravity, size=3)
    k_pitch = _unit("pitch_axis", pitch_axis)
    e_h = _unit("horizontal_axis", horizontal_axis)
    g_norm = float(np.linalg.norm(g_vec))
    e_up = -g_vec / g_norm if g_norm > 0 else np.array([0.0, 0.0, 1.0])
    bodies = chain.bodies
    n = len(bodies)
    if friction is not None:
        friction = tuple(friction)
        if len(friction) != n or not all(isinstance(fr, JointFriction) for fr in friction):
            raise InputError(
                f"friction has {len(friction)} entries; expected {n} JointFriction objects "
                f"(one per joint of {chain.limits.names}) or None."
            )

    q = ca.SX.sym("q", n)
    dq = ca.SX.sym("dq", n)
    ddq = ca.SX.sym("ddq", n)
    tau = ca.SX.sym("tau", n)
    base = ca.SX.sym("base", len(BASE_INPUTS))
    theta0 = ca.SX.sym("theta0")
    a_sym = ca.SX.sym("a", 3)
    cs = [(ca.cos(q[i]), ca.sin(q[i])) for i in range(n)]
    zero3 = ca.SX.zeros(3)
    minus_g = _sx(-g_vec)

    tau_id = _rnea(bodies, cs, dq, ddq, zero3, zero3, minus_g)
    h_fixed = _rnea(bodies, cs, dq, None, zero3, zero3, minus_g)
    g_fixed = _rnea(bodies, cs, None, None, zero3, zero3, minus_g)
    M = _crba(bodies, cs)
    f = friction_torque(dq, friction) if friction is not None else ca.SX.zeros(n, 1)

    # Moving base: the root turns about k by theta0; a_b - g folded into the root acceleration.
    th0, dth0, ddth0, ddxb, ddzb = (base[k] for k in range(len(BASE_INPUTS)))
    a_world = ddxb * _sx(e_h) + ddzb * _sx(e_up) - _sx(g_vec)
    a0 = _rodrigues_t(k_pitch, th0, a_world)
    w0, dw0 = dth0 * _sx(k_pitch), ddth0 * _sx(k_pitch)
    tau_b = _rnea(bodies, cs, dq, ddq, w0, dw0, a0)
    h_b = _rnea(bodies, cs, dq, None, w0, dw0, a0)
    G_b = _rnea(bodies, cs, None, None, zero3, zero3, _rodrigues_t(k_pitch, theta0, a_sym))

    ddq_fd = _ldl_solve(M, tau - h_fixed - f)
    ddq_fd_b = _ldl_solve(M, tau - h_b - f)
    Minv = _ldl_solve(M, ca.SX.eye(n))
    C = _christoffel(M, q, dq)
    Mdot = ca.jtimes(M.reshape((n * n, 1)), q, dq).reshape((n, n))

    # Kinematics and energy on the fixed base.
    R, p = ca.SX.eye(3), ca.SX.zeros(3)
    origins, axes = [], []
    V = 0
    for i, b in enumerate(bodies):
        c, s = cs[i]
        p = p + ca.mtimes(R, _sx(b.p))
        Rz = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
        R = ca.mtimes(ca.mtimes(R, _sx(b.E)), Rz)
        origins.append(p)
        axes.append(R[:, 2])
        # V = -sum m_i g . c_i, with m_i c_i = m_i p_i + R_i h_i in the base frame
        V = V + ca.dot(minus_g, b.mass * p + ca.mtimes(R, _sx(b.h)))
    p_tip = p + ca.mtimes(R, _sx(chain.tip_p))
    R_tip = ca.mtimes(R, _sx(chain.tip_R))
    J_lin = ca.jacobian(p_tip, q)
    J_ang = ca.horzcat(*axes)
    T = 0.5 * ca.dot(dq, ca.mtimes(M, dq))

    def fun(name: str, ins: list, outs: list, in_names: list[str], out_names: list[str]):
        if cse:
            outs = ca.cse(outs)
        return ca.Function(name, ins, outs, in_names, out_names)

    return UrdfArm(
        path=str(path),
        base_link=chain.base_link,
        tip_link=chain.tip_link,
        limits=chain.limits,
        gravity=tuple(float(x) for x in g_vec),
        M=fun("M", [q], [M], ["q"], ["M"]),
        C=fun("C", [q, dq], [C], ["q", "dq"], ["C"]),
        g=fun("g", [q], [g_fixed], ["q"], ["g"]),
        f=fun("f", [dq], [f], ["dq"], ["f"]),
        Mdot=fun("Mdot", [q, dq], [Mdot], ["q", "dq"], ["Mdot"]),
        Minv=fun("Minv", [q], [Minv], ["q"], ["Minv"]),
        inverse_dynamics=fun(
            "inverse_dynamics", [q, dq, ddq], [tau_id + f], ["q", "dq", "ddq"], ["tau"]
        ),
        forward_dynamics=fun(
            "forward_dynamics", [q, dq, tau], [ddq_fd], ["q", "dq", "tau"], ["ddq"]
        ),
        G_base=fun("G_base", [q, theta0, a_sym], [G_b], ["q", "theta0", "a"], ["G"]),
        inverse_dynamics_base=fun(
            "inverse_dynamics_base",
            [q, dq, ddq, base],
            [tau_b + f],
            ["q", "dq", "ddq", "base"],
            ["tau"],
        ),
        forward_dynamics_base=fun(
            "forward_dynamics_base",
            [q, dq, tau, base],
            [ddq_fd_b],
            ["q", "dq", "tau", "base"],
            ["ddq"],
        ),
        energy=fun("energy", [q, dq], [T, V], ["q", "dq"], ["T", "V"]),
        joint_positions=fun("joint_positions", [q], [ca.horzcat(*origins, p_tip)], ["q"], ["P"]),
        tip=fun("tip", [q], [p_tip], ["q"], ["p"]),
        tip_rotation=fun("tip_rotation", [q], [R_tip], ["q"], ["R"]),
        tip_jacobian=fun("tip_jacobian", [q], [J_lin], ["q"], ["J"]),
        tool_jacobian=fun("tool_jacobian", [q], [ca.vertcat(J_lin, J_ang)], ["q"], ["J"]),
    )
