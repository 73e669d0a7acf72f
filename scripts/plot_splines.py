"""The four trajectory methods of rcopt.interpolate side by side on one example.

Writes ``splines_methods.png`` (position, velocity, acceleration and jerk of "cubic", "improved",
"quintic" and "rational") into ``--out-dir`` and prints the rcopt.trajectory_metrics table as
Markdown (also written to ``--table`` when given). Used for docs/splines.md:

    python scripts/plot_splines.py --no-show

Everything computed here comes from the library; this file only chooses the example and draws.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import rcopt

#: Example: one joint, 9 waypoints (rad) at nonuniform knot times (s), at rest at both ends.
KNOT_TIMES_S = np.array([0.0, 0.5, 1.2, 1.6, 2.0, 2.4, 3.1, 3.6, 4.0])
WAYPOINTS_RAD = np.array([0.0, 0.25, 0.9, 1.0, 0.8, 0.85, 0.3, 0.1, 0.0])
#: Weights of the rational B-spline's n + 2 control points: heavier in the middle.
RATIONAL_WEIGHTS = np.array([1.0, 1.0, 1.5, 2.0, 2.0, 2.0, 2.0, 1.5, 1.0, 1.0, 1.0])
METHOD_STYLES = {
    "cubic": dict(color="tab:gray", linestyle="--"),
    "improved": dict(color="tab:red", linestyle="-"),
    "quintic": dict(color="tab:blue", linestyle="-"),
    "rational": dict(color="tab:green", linestyle=":"),
}


def build_trajectories() -> dict[str, rcopt.Trajectory]:
    """The example interpolated by every method (zero end velocities)."""
    out = {}
    for method in rcopt.splines.METHODS:
        weights = RATIONAL_WEIGHTS if method == "rational" else None
        out[method] = rcopt.interpolate(KNOT_TIMES_S, WAYPOINTS_RAD, method, weights=weights)
    return out


def metrics_table(trajectories: dict[str, rcopt.Trajectory]) -> str:
    """Markdown table of rcopt.trajectory_metrics for each method."""
    header = (
        "| method | max jerk jump (rad/s^3) | acc(0) (rad/s^2) | acc(T) (rad/s^2) "
        "| RMS jerk (rad/s^3) | peak jerk (rad/s^3) | peak acc (rad/s^2) "
        "| int jerk^2 (rad^2/s^5) | waypoint error (rad) |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for method, traj in trajectories.items():
        m = rcopt.trajectory_metrics(traj)
        values = [
            m.max_jerk_jump,
            m.start_acceleration,
            m.end_acceleration,
            m.rms_jerk,
            m.peak_jerk,
            m.peak_acceleration,
            m.integrated_squared_jerk,
            m.waypoint_error,
        ]
        cells = " | ".join(f"{float(v[0]):.3g}" for v in values)
        rows.append(f"| {method} | {cells} |")
    return header + "\n".join(rows) + "\n"


def plot(trajectories: dict[str, rcopt.Trajectory], path: Path, sample_time_s: float) -> None:
    """Position, velocity, acceleration and jerk of every method, sampled on a uniform grid."""
    import matplotlib.pyplot as plt

    labels = ["q (rad)", "dq (rad/s)", "ddq (rad/s^2)", "dddq (rad/s^3)"]
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for method, traj in trajectories.items():
        samples = traj.sample(sample_time_s)
        for ax, values in zip(
            axes, (samples.q, samples.dq, samples.ddq, samples.dddq), strict=True
        ):
            ax.plot(samples.t, values, label=method, linewidth=1.4, **METHOD_STYLES[method])
    axes[0].plot(KNOT_TIMES_S, WAYPOINTS_RAD, "ko", markersize=4, label="waypoints")
    for ax, label in zip(axes, labels, strict=True):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        for tk in KNOT_TIMES_S:
            ax.axvline(tk, color="k", alpha=0.08, linewidth=0.8)
    axes[0].legend(ncol=5, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, 1.25))
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out-dir",
        type=Path,
        default=Path("docs/figures"),
        help="folder for splines_methods.png (default docs/figures)",
    )
    parser.add_argument(
        "--table",
        type=Path,
        default=None,
        help="also write the metrics table (Markdown) to this file",
    )
    parser.add_argument(
        "--sample-time",
        type=float,
        default=1e-3,
        help="sampling step of the plotted curves, s (default 1e-3)",
    )
    parser.add_argument("--no-show", action="store_true", help="do not open a window")
    args = parser.parse_args(argv)

    import matplotlib

    if args.no_show:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trajectories = build_trajectories()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    table = metrics_table(trajectories)
    if args.table is not None:
        args.table.write_text(table)
    figure = args.out_dir / "splines_methods.png"
    plot(trajectories, figure, args.sample_time)
    print(table)
    print(f"wrote {figure}")
    if not args.no_show:
        plt.show()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
