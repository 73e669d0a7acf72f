"""Seconds to draw the report's Q-filter figure, beside two figures the report already draws.

Designs painting_real with Delta = 5 ms and the file's ``q_filter_cutoff_hz = "design"``
(``rcopt.pipeline.design``, the rational method, 2 trials, nominal scope), then draws
``q_filter.png`` (``rcopt.q_filter.q_filter_figure``), ``rms.png`` and ``tracking_error.png``
in turn, ``--runs`` rounds after one warm-up, so that the machine's load falls on each alike.
Prints each round's seconds, the ratios, the designed cutoff and the load average.

    python benchmarks/q_filter_figure.py [--runs 5]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from rcopt.pipeline import design
from rcopt.problem import load_problem, problems_dir
from rcopt.q_filter import q_filter_figure
from rcopt.report_figures import _plot_rms, _plot_tracking_error


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="rounds after the warm-up")
    args = parser.parse_args()
    text = (problems_dir() / "painting_real.toml").read_text().replace(
        "Delta_s = 0.001\n", 'Delta_s = 0.005\nq_filter_cutoff_hz = "design"\n', 1)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "painting_real_5ms.toml"
        path.write_text(text)
        spec = load_problem(path)
    res = design(spec, methods=["rational"], iterations=2, codegen=False, scope="nominal")
    sim = res.methods["rational"].simulation
    print(f"load before: {os.getloadavg()[0]:.2f}; cutoff {res.spec.ilc.q_filter_cutoff_hz:.4g} Hz")
    draw = (("q_filter.png", lambda: q_filter_figure(res.spec, sim)),
            ("rms.png", lambda: _plot_rms(res)),
            ("tracking_error.png", lambda: _plot_tracking_error(res)))
    for _, f in draw:  # warm-up: imports, font cache
        f()
    for k in range(args.runs):
        s = {}
        for name, f in draw:
            t = time.perf_counter()
            f()
            s[name] = time.perf_counter() - t
        print(f"round {k + 1}: " + ", ".join(f"{n} {v:.3f} s" for n, v in s.items())
              + f"; q_filter / rms {s['q_filter.png'] / s['rms.png']:.2f}, q_filter / "
              f"tracking_error {s['q_filter.png'] / s['tracking_error.png']:.2f}")
    print(f"load after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
