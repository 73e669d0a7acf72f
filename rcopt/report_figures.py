"""The figures of the design report, rendered to PNG bytes (matplotlib, Agg canvas).

:func:`render_figures` draws the six figures of :data:`FIGURES` from a
:class:`rcopt.pipeline.DesignResult` and returns each as PNG bytes, which
:func:`rcopt.report.write_report` writes to the folder and embeds in report.html (no file is
written and read back). Each reference is evaluated once per time grid, for every joint at once.

matplotlib is used through ``Figure`` and ``FigureCanvasAgg`` directly: no pyplot, no global
state, no GUI backend.

Examples
--------
>>> from rcopt.report_figures import FIGURES
>>> [name for name, _caption in FIGURES][:3]
['references.png', 'derivatives.png', 'task_space.png']
"""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rcopt._background import run_beside
from rcopt.dynamics import PlanarArm
from rcopt.pipeline import DesignResult

if TYPE_CHECKING:  # pragma: no cover
    from rcopt._background import Worker

__all__ = ["FIGURES", "RenderedFigure", "render_figures"]

#: Figures of the report: file name and one-line caption, in the order shown (for a problem
#: with a ``[joint_path]``, two captions are replaced by those of ``_JOINT_PATH_CAPTIONS``).
FIGURES: tuple[tuple[str, str], ...] = (
    ("references.png", "Joint references q_r(t) of each method; the three parts are shaded and "
     "the dots are the knots."),
    ("derivatives.png", "Velocity, acceleration and jerk of each reference; dashed lines are the "
     "limits of [design.limits]."),
    ("task_space.png", "The arm drawn along the designed path (best method), the desired path and "
     "its waypoints; right: the process part up close, each method's tool-tip path."),
    ("tracking_error.png", "Tracking error e = q_r - q in the first and the last trial (note the "
     "different scales)."),
    ("rms.png", "RMS tracking error against trial number, log scale: the learning at work."),
    ("torques.png", "Applied joint torques in the last trial; dashed: the design torque limits."),
)

_JOINT_PATH_CAPTIONS = {
    "references.png": "Joint references q_r(t) of each method; the dots are the waypoints of "
    "the [joint_path].",
    "task_space.png": "The arm drawn along the reference (best method) and each method's "
    "tool-tip path; the reference is a [joint_path], so there is no desired path to compare "
    "with.",
}

#: Points of the time grids on which the references are evaluated (once per grid and method).
_GRID_REFERENCES = 3000
_GRID_DERIVATIVES = 4000
_GRID_TASK_SPACE = 1500
#: Poses of the arm drawn along the best method's reference (in the plane, and in 3-D).
_N_POSES = 12
_N_POSES_3D = 7

_PART_NAMES = ("approach", "process", "retract")
_PART_COLORS = ("#eeeeee", "#fff3c4", "#eeeeee")
_METHOD_COLORS = {
    "cubic": "#1f77b4",
    "improved": "#d62728",
    "quintic": "#2ca02c",
    "rational": "#9467bd",
    "rest_to_rest": "#8c564b",
}
_METHOD_STYLES = {"cubic": "-", "improved": "--", "quintic": "-.", "rational": ":"}


@dataclass(frozen=True, kw_only=True)
class RenderedFigure:
    """One figure of the report, drawn."""

    name: str
    """File name in the report folder, e.g. ``"references.png"``."""
    caption: str
    """One-line caption."""
    png: bytes
    """The figure as PNG bytes."""


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def _color(method: str, k: int) -> str:
    return _METHOD_COLORS.get(method, f"C{k % 10}")


def _style(method: str) -> str:
    return _METHOD_STYLES.get(method, "-")


def _bounds(result: DesignResult) -> np.ndarray | None:
    for m in result.methods.values():
        if m.reference.part_bounds_s is not None:
            return np.asarray(m.reference.part_bounds_s, dtype=float)
    return None


def _shade(ax: Any, bounds: np.ndarray | None, *, labels: bool = False) -> None:
    if bounds is None:
        return
    for p in range(3):
        ax.axvspan(bounds[p], bounds[p + 1], color=_PART_COLORS[p], zorder=0, lw=0)
        if labels:
            ax.text(
                0.5 * (bounds[p] + bounds[p + 1]), 1.0, _PART_NAMES[p], ha="center", va="bottom",
                transform=ax.get_xaxis_transform(), fontsize=8, color="#555555",
            )


def _time_grid(result: DesignResult, n: int) -> np.ndarray:
    T = max(m.reference.duration_s for m in result.methods.values())
    return np.linspace(0.0, T, n)


def _sample(
    result: DesignResult, t: np.ndarray, orders: tuple[int, ...]
) -> dict[str, dict[int, np.ndarray]]:
    """Each method's reference on the grid ``t``: per method, per derivative order ``nu``, an
    array of shape (len(t), n_joints). One evaluation per method and order, all joints at
    once."""
    return {
        name: {
            nu: np.asarray(m.reference.trajectory(t, nu), dtype=float).reshape(t.size, -1)
            for nu in orders
        }
        for name, m in result.methods.items()
    }


#: Above this many joints the per-joint figures are laid out in a grid (two columns, or one row
#: per joint for the derivatives) so that six or seven joints stay readable; up to it they are
#: as they always were.
_COMPACT_ABOVE = 3


def _joint_axes(fig: Any, n: int) -> list[Any]:
    """One axes per joint: a column for up to :data:`_COMPACT_ABOVE` joints, else two
    columns (joint j at row j // 2, column j % 2), all with a shared time axis."""
    if n <= _COMPACT_ABOVE:
        return list(fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0])
    rows = -(-n // 2)
    grid = fig.subplots(rows, 2, sharex=True, squeeze=False)
    for ax in grid.ravel()[n:]:
        ax.set_visible(False)
    return list(grid.ravel()[:n])


def _joint_figure(n: int) -> Any:
    """The figure of :func:`_joint_axes`: 8 x (2.3 n + 0.8) in, or 12 in wide in two columns."""
    if n <= _COMPACT_ABOVE:
        return _figure(8.0, 2.3 * n + 0.8)
    return _figure(12.0, 2.1 * -(-n // 2) + 1.0)


def _bottom(axes: Sequence[Any]) -> list[Any]:
    """The axes at the bottom of each column of :func:`_joint_axes` (they get the time label)."""
    if len(axes) <= _COMPACT_ABOVE:
        return [axes[-1]]
    return list(axes[-2:])


def _limit_lines(ax: Any, limit: Any, j: int) -> None:
    if limit is None:
        return
    v = float(np.asarray(limit, dtype=float).reshape(-1)[j])
    for s in (-1, 1):
        ax.axhline(s * v, color="k", ls="--", lw=0.8, alpha=0.6)


def _legend(fig: Any, ax: Any) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside upper center", ncols=min(len(labels), 5),
                   frameon=False)


def _plot_references(result: DesignResult) -> bytes:
    n = result.spec.n_joints
    fig = _joint_figure(n)
    axes = _joint_axes(fig, n)
    bounds = _bounds(result)
    t = _time_grid(result, _GRID_REFERENCES)
    refs = _sample(result, t, (0,))
    for j, ax in enumerate(axes):
        _shade(ax, bounds, labels=j == 0)
        for k, m in enumerate(result.methods.values()):
            q = refs[m.method][0]
            ax.plot(t, q[:, j], _style(m.method), color=_color(m.method, k), lw=1.4,
                    label=m.method)
            kt = np.asarray(m.reference.knot_times)
            ax.plot(kt, np.asarray(m.reference.joint_points)[:, j], ".", color=_color(m.method, k),
                    ms=4)
        ax.set_ylabel(f"$q_{{r,{j + 1}}}$, rad")
        ax.grid(True, alpha=0.3)
        ax.margins(x=0)
    for ax in _bottom(axes):
        ax.set_xlabel("time t, s")
    _legend(fig, axes[0])
    return _png(fig)


def _plot_derivatives(result: DesignResult) -> bytes:
    n = result.spec.n_joints
    lim = result.spec.design.limits
    if n <= _COMPACT_ABOVE:
        fig = _figure(4.2 * n + 0.6, 7.2)
        axes = fig.subplots(3, n, sharex=True, squeeze=False)
    else:  # one row per joint, velocity, acceleration and jerk side by side
        fig = _figure(12.0, 1.8 * n + 1.0)
        axes = fig.subplots(n, 3, sharex=True, squeeze=False).T
    bounds = _bounds(result)
    t = _time_grid(result, _GRID_DERIVATIVES)
    refs = _sample(result, t, (1, 2, 3))
    rows = (
        (1, "velocity", "rad/s", lim.velocity_rad_s),
        (2, "acceleration", "rad/s$^2$", lim.acceleration_rad_s2),
        (3, "jerk", "rad/s$^3$", None),
    )
    for r, (nu, name, unit, limit) in enumerate(rows):
        for j in range(n):
            ax = axes[r, j]
            _shade(ax, bounds, labels=r == 0 if n <= _COMPACT_ABOVE else j == 0)
            for k, m in enumerate(result.methods.values()):
                y = refs[m.method][nu]
                ax.plot(t, y[:, j], _style(m.method), color=_color(m.method, k), lw=1.1,
                        label=m.method)
            _limit_lines(ax, limit, j)
            ax.set_ylabel(f"{name} joint {j + 1}, {unit}" if n <= _COMPACT_ABOVE
                          else f"{name} {j + 1},\n{unit}")
            ax.grid(True, alpha=0.3)
            ax.margins(x=0)
        for ax in (axes[-1, :] if n <= _COMPACT_ABOVE else axes[:, -1]):
            ax.set_xlabel("time t, s")
    _legend(fig, axes[0, 0])
    return _png(fig)


def _tips(arm: PlanarArm, q: np.ndarray) -> np.ndarray:
    """Tool-tip positions (m, 2) of joint angles q (m, n)."""
    f = arm.tip.map(q.shape[0])
    return np.asarray(f(q.T)).T


def _plot_task_space(result: DesignResult) -> bytes:
    arm, spec = result.arm, result.spec
    fig = _figure(10.0 if spec.path is not None else 6.5, 5.0)
    if spec.path is not None:
        ax, zoom = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1.0]})
        panels = (ax, zoom)
    else:  # a joint-space reference: no desired path, nothing to zoom into
        ax, zoom = fig.add_subplot(), None
        panels = (ax,)
    best = result.best_method or next(iter(result.methods))
    t = _time_grid(result, _GRID_TASK_SPACE)
    refs = _sample(result, t, (0,))
    wp = None if spec.path is None else np.asarray(spec.path.waypoints, dtype=float)
    parts = None if spec.path is None else spec.path.parts
    # the arm, stroboscopically, coloured by time
    m_best = result.methods[best]
    n_poses = _N_POSES
    T = m_best.reference.duration_s
    ts = np.linspace(0.0, T, n_poses)
    qs = np.asarray(m_best.reference.trajectory(ts, 0)).reshape(n_poses, -1)
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    cmap = colormaps["viridis"]
    norm = Normalize(0.0, T)
    for tk, q in zip(ts, qs, strict=True):
        P = np.asarray(arm.joint_positions(q))
        c = cmap(norm(tk))
        ax.plot(P[0], P[1], "-", color=c, lw=1.8, alpha=0.75, solid_capstyle="round", zorder=2)
        ax.plot(P[0, 1:-1], P[1, 1:-1], "o", color=c, ms=3.5, zorder=3)
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="time of the pose, s",
                 shrink=0.8, pad=0.01)
    ax.plot([0], [0], "ks", ms=9, zorder=4, label="base")
    for k, m in enumerate(result.methods.values()):
        tip = _tips(arm, refs[m.method][0])
        for a in panels:
            a.plot(tip[:, 0], tip[:, 1], _style(m.method), color=_color(m.method, k), lw=1.4,
                   label=f"tip, {m.method}", zorder=5)
    if wp is not None and parts is not None and zoom is not None:
        a0, b0 = parts
        for a in panels:
            a.plot(wp[:, 0], wp[:, 1], "--", color="#444444", lw=0.9, label="desired path",
                   zorder=4)
            a.plot(wp[a0 : b0 + 1, 0], wp[a0 : b0 + 1, 1], "o", color="#ff7f0e", ms=6, mfc="none",
                   mew=1.6, label="process waypoints", zorder=6)
            others = np.r_[0:a0, b0 + 1 : len(wp)]
            a.plot(wp[others, 0], wp[others, 1], "x", color="#444444", ms=6,
                   label="other waypoints", zorder=6)
        # a square window around the process waypoints, a little larger than they are
        proc = wp[a0 : b0 + 1]
        centre = 0.5 * (proc.min(axis=0) + proc.max(axis=0))
        half = 0.5 * np.ptp(proc, axis=0).max() * 1.15 + 0.02
        zoom.set_xlim(centre[0] - half, centre[0] + half)
        zoom.set_ylim(centre[1] - half, centre[1] + half)
        zoom.set_title("process part, tool-tip paths", fontsize=10)
        zoom.set_aspect("equal", adjustable="box")
    ax.set_title(f"the arm along the path ({best} reference)", fontsize=10)
    ax.set_aspect("equal", adjustable="datalim")
    for a in panels:
        a.set_xlabel("x, m")
        a.grid(True, alpha=0.3)
    ax.set_ylabel("y, m")
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4),
               frameon=False, fontsize=9)
    return _png(fig)


def _plane_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre and two in-plane unit directions of the best-fit plane of ``points`` (k, 3)
    (principal axes, the first the longer extent), for drawing the process part flat."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre)
    u, v = vt[0], vt[1]
    # point u and v along the positive side of their largest base-frame component (stable
    # orientation of the drawing: "right" and "up" for a vertical panel)
    u = u * np.sign(u[np.argmax(np.abs(u))])
    v = v * np.sign(v[np.argmax(np.abs(v))])
    return centre, u, v


def _direction(u: np.ndarray) -> str:
    """A unit direction in words: ``"y"`` or ``"-z"`` along a base axis, else its components."""
    k = int(np.argmax(np.abs(u)))
    if abs(abs(u[k]) - 1.0) < 1e-6:
        return ("" if u[k] > 0 else "-") + "xyz"[k]
    return "along (" + ", ".join(f"{c:.2f}" for c in np.where(np.abs(u) < 5e-3, 0.0, u)) + ")"


def _plot_task_space_3d(result: DesignResult) -> bytes:
    """The spatial arm (a URDF's): left, the arm in 3-D at a few poses along the best
    method's reference, drawn through the origins of its joint frames (forward kinematics of
    the model), with the spray direction (the tool's z axis) at each pose, every method's
    tool-tip path, the desired path and its waypoints; right, the process part in the plane of
    its waypoints, where the accuracy matters."""
    arm, spec = result.arm, result.spec
    fig = _figure(12.0, 6.0)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    zoom = fig.add_subplot(1, 2, 2) if spec.path is not None else None
    best = result.best_method or next(iter(result.methods))
    t = _time_grid(result, _GRID_TASK_SPACE)
    refs = _sample(result, t, (0,))
    m_best = result.methods[best]
    T = m_best.reference.duration_s
    n_poses = _N_POSES_3D
    ts = np.linspace(0.0, T, n_poses)
    qs = np.asarray(m_best.reference.trajectory(ts, 0)).reshape(n_poses, -1)
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    cmap = colormaps["viridis"]
    norm = Normalize(0.0, T)
    pts = [np.zeros((1, 3))]
    tool = 0.08  # m, length of the drawn spray direction
    for tk, q in zip(ts, qs, strict=True):
        # the base origin, then the joint-frame origins and the tool tip (model's FK)
        P = np.hstack([np.zeros((3, 1)), np.asarray(arm.joint_positions(q), dtype=float)])
        z = np.asarray(arm.tip_rotation(q), dtype=float)[:, 2]
        c = cmap(norm(tk))
        ax.plot(P[0], P[1], P[2], "-", color=c, lw=2.0, alpha=0.8, solid_capstyle="round")
        ax.plot(P[0, 1:-1], P[1, 1:-1], P[2, 1:-1], "o", color=c, ms=3)
        tip = P[:, -1]
        ax.plot(*np.c_[tip, tip + tool * z], "-", color="#d62728", lw=1.0)
        pts.append(P.T)
    ax.plot([0], [0], [0], "ks", ms=8, label="base")
    ax.plot([], [], "-", color="#d62728", lw=1.0, label="spray direction (tool z)")
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="time of the pose, s",
                 shrink=0.6, pad=0.08)
    plane = None
    for k, m in enumerate(result.methods.values()):
        tip = _tips(arm, refs[m.method][0])
        pts.append(tip)
        ax.plot(tip[:, 0], tip[:, 1], tip[:, 2], _style(m.method), color=_color(m.method, k),
                lw=1.3, label=f"tip, {m.method}")
    if spec.path is not None and zoom is not None:
        wp = np.asarray(spec.path.waypoints, dtype=float)
        a0, b0 = spec.path.parts
        others = np.r_[0:a0, b0 + 1 : len(wp)]
        ax.plot(wp[:, 0], wp[:, 1], wp[:, 2], "--", color="#444444", lw=0.9,
                label="desired path")
        ax.plot(wp[a0 : b0 + 1, 0], wp[a0 : b0 + 1, 1], wp[a0 : b0 + 1, 2], "o",
                color="#ff7f0e", ms=5, mfc="none", mew=1.4, label="process waypoints")
        ax.plot(wp[others, 0], wp[others, 1], wp[others, 2], "x", color="#444444", ms=5,
                label="other waypoints")
        # the painted area: the process waypoints' rectangle in their plane, a margin around
        proc = wp[a0 : b0 + 1]
        centre, u, v = _plane_axes(proc)
        pu, pv = (proc - centre) @ u, (proc - centre) @ v
        margin = 0.05
        cu = np.array([pu.min(), pu.max(), pu.max(), pu.min(), pu.min()]) + margin * np.array(
            [-1, 1, 1, -1, -1])
        cv = np.array([pv.min(), pv.min(), pv.max(), pv.max(), pv.min()]) + margin * np.array(
            [-1, -1, 1, 1, -1])
        rect = centre + np.outer(cu, u) + np.outer(cv, v)
        ax.plot(rect[:, 0], rect[:, 1], rect[:, 2], "-", color="#ff7f0e", lw=0.8, alpha=0.7,
                label="process area")
        plane = (centre, u, v)
        # right: the process part in its plane
        for k, m in enumerate(result.methods.values()):
            tip = _tips(arm, refs[m.method][0])
            inside = (t >= m.reference.part_bounds_s[1]) & (t <= m.reference.part_bounds_s[2])
            d = tip[inside] - centre
            zoom.plot(d @ u, d @ v, _style(m.method), color=_color(m.method, k), lw=1.3,
                      label=f"tip, {m.method}")
        zoom.plot(pu, pv, "--", color="#444444", lw=0.9)
        zoom.plot(pu, pv, "o", color="#ff7f0e", ms=6, mfc="none", mew=1.6)
        zoom.set_aspect("equal", adjustable="datalim")
        zoom.set_xlabel(f"{_direction(u)} from the centre of the process waypoints, m")
        zoom.set_ylabel(f"{_direction(v)}, m")
        zoom.set_title("process part in the plane of its waypoints, tool-tip paths",
                       fontsize=10)
        zoom.grid(True, alpha=0.3)
    # equal scale on the three axes around everything drawn
    allp = np.vstack(pts)
    mid = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = 0.5 * np.ptp(allp, axis=0).max() * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    if plane is not None:
        # look at the process area's face (its in-plane directions as in the right panel:
        # u to the right), from 35 degrees to the side and above
        normal = np.cross(plane[1], plane[2])
        azim = float(np.degrees(np.arctan2(normal[1], normal[0]))) + 35.0
        ax.view_init(elev=22.0, azim=azim)
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_zlabel("z, m")
    ax.set_title(f"the arm along the path ({best} reference), {arm.n_joints} joints",
                 fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4),
               frameon=False, fontsize=9)
    return _png(fig)


def _scale(values: np.ndarray) -> tuple[float, str]:
    """A factor and unit (rad, mrad, urad, nrad) that put the peak of ``values`` in [1, 1000)."""
    peak = float(np.nanmax(np.abs(values))) if values.size else 0.0
    for factor, unit in ((1.0, "rad"), (1e3, "mrad"), (1e6, r"$\mu$rad"), (1e9, "nrad")):
        if peak * factor >= 1.0:
            return factor, unit
    return 1e9, "nrad"


def _plot_tracking_error(result: DesignResult) -> bytes:
    n = result.spec.n_joints
    fig = _figure(10.0, (2.4 if n <= _COMPACT_ABOVE else 1.8) * n + 1.0)
    axes = fig.subplots(n, 2, sharex=True, squeeze=False)
    bounds = _bounds(result)
    for c, which in enumerate(("first", "last")):
        for j in range(n):
            ax = axes[j, c]
            _shade(ax, bounds, labels=j == 0)
            sigs = [getattr(m.simulation, which) for m in result.methods.values()]
            factor, unit = _scale(np.concatenate([s.e[:, j] for s in sigs]))
            for k, (m, sig) in enumerate(zip(result.methods.values(), sigs, strict=True)):
                ax.plot(sig.t, factor * sig.e[:, j], _style(m.method), color=_color(m.method, k),
                        lw=1.0, label=m.method)
            if j == 0:
                trial = max(getattr(m.simulation, which).trial for m in result.methods.values())
                ax.set_title(f"{which} trial (i = {trial})", fontsize=10, pad=14)
            ax.set_ylabel(f"$e_{j + 1}$, {unit}")
            ax.grid(True, alpha=0.3)
            ax.margins(x=0)
        axes[-1, c].set_xlabel("time t, s")
    _legend(fig, axes[0, 0])
    return _png(fig)


def _plot_rms(result: DesignResult) -> bytes:
    fig = _figure(7.0, 4.2)
    ax = fig.add_subplot()
    for k, m in enumerate(result.methods.values()):
        r = np.asarray(m.simulation.rms_rad)
        i = np.arange(1, r.size + 1)
        ax.semilogy(i, r, _style(m.method), color=_color(m.method, k), lw=1.5,
                    marker="o" if r.size <= 20 else None, ms=4,
                    label=f"{m.method}: {r[0]:.2e} -> {r[-1]:.2e} rad"
                    + ("" if m.diverged_at is None else f" (diverged at trial {m.diverged_at})"))
        if m.diverged_at is not None:
            ax.plot([r.size], [r[-1]], "x", color=_color(m.method, k), ms=10, mew=2)
    ax.set_xlabel("trial i")
    ax.set_ylabel("RMS tracking error, rad")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=9)
    if max(m.simulation.n_trials for m in result.methods.values()) <= 20:
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    return _png(fig)


def _plot_rms_joints(result: DesignResult) -> bytes:
    """Many joints: left, the RMS error of each method against the trial (as
    :func:`_plot_rms`); right, each joint's RMS error against the trial (best method), whose
    sizes differ by orders of magnitude along a spatial arm."""
    fig = _figure(12.0, 4.6)
    ax, per = fig.subplots(1, 2)
    for k, m in enumerate(result.methods.values()):
        r = np.asarray(m.simulation.rms_rad)
        ax.semilogy(np.arange(1, r.size + 1), r, _style(m.method), color=_color(m.method, k),
                    lw=1.5, label=f"{m.method}: {r[0]:.2e} -> {r[-1]:.2e} rad"
                    + ("" if m.diverged_at is None else f" (diverged at trial {m.diverged_at})"))
        if m.diverged_at is not None:
            ax.plot([r.size], [r[-1]], "x", color=_color(m.method, k), ms=10, mew=2)
    best = result.best_method or next(iter(result.methods))
    rj = np.asarray(result.methods[best].simulation.rms_joint_rad, dtype=float)
    i = np.arange(1, rj.shape[0] + 1)
    for j in range(rj.shape[1]):
        per.semilogy(i, rj[:, j], "-", color=f"C{j % 10}", lw=1.3,
                     label=f"joint {j + 1}: {rj[0, j]:.1e} -> {rj[-1, j]:.1e}")
    ax.set_title("all joints, each method", fontsize=10)
    per.set_title(f"per joint ({best} reference)", fontsize=10)
    for a in (ax, per):
        a.set_xlabel("trial i")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    ax.set_ylabel("RMS tracking error, rad")
    return _png(fig)


def _plot_torques(result: DesignResult) -> bytes:
    n = result.spec.n_joints
    fig = _joint_figure(n)
    axes = _joint_axes(fig, n)
    bounds = _bounds(result)
    lim = result.spec.design.limits.torque_Nm
    for j, ax in enumerate(axes):
        _shade(ax, bounds, labels=j == 0)
        for k, m in enumerate(result.methods.values()):
            sig = m.simulation.last
            ax.plot(sig.t, sig.tau[:, j], _style(m.method), color=_color(m.method, k), lw=1.1,
                    label=f"{m.method} (trial {sig.trial})")
        _limit_lines(ax, lim, j)
        ax.set_ylabel(rf"$\tau_{j + 1}$, N m")
        ax.grid(True, alpha=0.3)
        ax.margins(x=0)
    for ax in _bottom(axes):
        ax.set_xlabel("time t, s")
    _legend(fig, axes[0])
    return _png(fig)


_PLOTTERS: Mapping[str, Callable[[DesignResult], bytes]] = {
    "references.png": _plot_references,
    "derivatives.png": _plot_derivatives,
    "task_space.png": _plot_task_space,
    "tracking_error.png": _plot_tracking_error,
    "rms.png": _plot_rms,
    "torques.png": _plot_torques,
}


#: A spatial (URDF) arm's figures that differ from the planar arm's: plotter and caption.
_SPATIAL: Mapping[str, tuple[Callable[[DesignResult], bytes], str]] = {
    "task_space.png": (
        _plot_task_space_3d,
        "Left: the arm in 3-D at a few poses along the designed path (best method), drawn "
        "through its joint-frame origins from the model's forward kinematics, with the spray "
        "direction (tool z axis) in red, each method's tool-tip path, the desired path, its "
        "waypoints and the process area; right: the process part in the plane of its "
        "waypoints.",
    ),
    "rms.png": (
        _plot_rms_joints,
        "RMS tracking error against trial number, log scale: left each method over all "
        "joints, right each joint of the best method.",
    ),
}


def render_figures(
    result: DesignResult, *, worker: Worker | None = None
) -> tuple[RenderedFigure, ...]:
    """Draw the figures of :data:`FIGURES` for a design, as PNG bytes.

    Parameters
    ----------
    result : DesignResult
        From :func:`rcopt.pipeline.design`.
    worker : rcopt._background.Worker, optional
        A background process that draws some of the figures whenever it is idle
        (:func:`rcopt._background.run_beside`); the bytes are the same.

    Returns
    -------
    tuple of RenderedFigure
        In the order of :data:`FIGURES`; for a problem with a ``[joint_path]`` there are no
        parts to shade and the task-space figure shows the arm and the tool-tip paths only,
        and their captions say so. For a URDF arm the task-space figure is 3-D (the arm
        through its joint frames, the spray direction, the process part in its plane) and the
        RMS figure adds each joint's RMS error; above three joints the per-joint figures are
        laid out in a grid.
    """
    out = []
    spatial = result.spec.robot.is_urdf
    chosen = [(_PLOTTERS[name], caption) if not (spatial and name in _SPATIAL) else _SPATIAL[name]
              for name, caption in FIGURES]
    pngs = run_beside(worker, [(plot, (result,)) for plot, _caption in chosen])
    for (name, _), (_plot, caption), png in zip(FIGURES, chosen, pngs, strict=True):
        if result.spec.path is None:
            caption = _JOINT_PATH_CAPTIONS.get(name, caption)
        out.append(RenderedFigure(name=name, caption=caption, png=png))
    return tuple(out) + _q_filter_figures(result)


def _q_filter_figures(result: DesignResult) -> tuple[RenderedFigure, ...]:
    """The PD law's Q-filter figure (:mod:`rcopt.q_filter`) where it applies, else none."""
    from rcopt.q_filter import FIGURE_CAPTION, FIGURE_NAME, q_filter_figure, shows_q_filter_figure

    if not shows_q_filter_figure(result.spec):
        return ()
    sim = result.methods[result.best_method or next(iter(result.methods))].simulation
    return (RenderedFigure(name=FIGURE_NAME, caption=FIGURE_CAPTION,
                           png=q_filter_figure(result.spec, sim)),)

