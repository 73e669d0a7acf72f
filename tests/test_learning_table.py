"""The table form of a learning law: the u_l file the generated C package loads between trials.

Oracle: the compiled package itself. A C program built from the package's controller sources
reads the file, hands it to ``rcopt_set_feedforward`` and runs the controller step at sampled k
with the compiled-in and with the loaded table; the torque must differ by exactly the change
of u_l (tau = u_b + u_l - tau_hat, no saturation in painting).
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from rcopt._native import find_compiler
from rcopt.errors import InputError
from rcopt.ilc import AnticipatoryILC
from rcopt.learning import PDLaw, TrialData
from rcopt.learning.table import (
    law_table,
    read_trial_log,
    read_u_l_table,
    state_of_table,
    u_l_table_bytes,
    write_u_l_table,
)

LOADER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "rcopt_controller.h"

static double u_file[RCOPT_TABLE_SIZE + 1];
static double work[RCOPT_STEP_WORK_SIZE + 1];

int main(int argc, char **argv)
{
    rcopt_tables compiled, loaded;
    double z[RCOPT_STATE_SIZE], z_next[RCOPT_STATE_SIZE];
    double tau0[RCOPT_N_JOINTS], tau1[RCOPT_N_JOINTS];
    size_t got;
    int k, j, stride;
    FILE *f;
    if (argc < 3) return 2;
    f = fopen(argv[1], "rb");
    if (f == NULL) return 2;
    got = fread(u_file, sizeof(double), RCOPT_TABLE_SIZE + 1, f);
    fclose(f);
    if (got != RCOPT_TABLE_SIZE) { printf("size %lu\n", (unsigned long)got); return 3; }
    stride = atoi(argv[2]);
    rcopt_tables_init(&compiled);
    rcopt_tables_init(&loaded);
    if (rcopt_set_feedforward(&loaded, u_file) != RCOPT_OK) return 4;
    for (k = 0; k < RCOPT_N_SAMPLES; k += stride) {
        const double *q = rcopt_q_r_table + k * RCOPT_N_JOINTS;
        const double *dq = rcopt_dq_r_table + k * RCOPT_N_JOINTS;
        if (rcopt_observer_init(q, dq, z) != RCOPT_OK) return 5;
        if (rcopt_controller_step(&compiled, k, q, dq, z, tau0, z_next, work)) return 6;
        if (rcopt_controller_step(&loaded, k, q, dq, z, tau1, z_next, work)) return 6;
        for (j = 0; j < RCOPT_N_JOINTS; ++j) {
            printf("%d %d %.17g %.17g\n", k, j, tau1[j] - tau0[j], u_file[k * RCOPT_N_JOINTS + j]);
        }
    }
    return 0;
}
"""


def test_table_bytes_are_sample_major_little_endian_doubles(tmp_path):
    u = np.arange(6.0).reshape(3, 2) * 0.25
    assert u_l_table_bytes(u) == np.array(u, dtype="<f8").tobytes()
    p = write_u_l_table(tmp_path / "u.bin", u)
    assert p.stat().st_size == 48
    np.testing.assert_array_equal(read_u_l_table(p, 3, 2), u)
    with pytest.raises(InputError, match="48 bytes; expected 64"):
        read_u_l_table(p, 4, 2)
    with pytest.raises(InputError, match="u_l has shape"):
        write_u_l_table(tmp_path / "bad.bin", np.array([1.0, np.nan]))
    assert not (tmp_path / "bad.bin").exists()
    assert [x.name for x in tmp_path.iterdir()] == ["u.bin"]  # no temporary left behind


def test_law_table_is_the_laws_next_input(tmp_path):
    ilc = AnticipatoryILC(form="torque", kp=[3.0, 2.0], kd=[0.0, 0.0], delta=1,
                          sample_time_s=1e-3)
    law = PDLaw(ilc=ilc)
    rng = np.random.default_rng(2)
    e = rng.standard_normal((5, 2))
    z = np.zeros_like(e)
    state = law.update(law.initial_state(5), TrialData(e=e, de=z, u_l=z, tau_hat=z))
    p = law_table(law, state, tmp_path / "next.bin")
    np.testing.assert_array_equal(read_u_l_table(p, 5, 2), law.learning_input(state))


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler (gcc, cc, $CC)")
def test_the_compiled_package_loads_the_table(tmp_path):
    from rcopt import codegen as cg
    from rcopt.problem import load_problem, problems_dir

    spec = load_problem(problems_dir() / "painting.toml")
    pkg = cg.write_package(spec, tmp_path / "pkg", iterations=2)
    out = pkg.out_dir
    N1, n = pkg.n_samples, spec.n_joints
    u_compiled = pkg.loop.law.learning_input(pkg.v)
    delta = np.random.default_rng(9).uniform(-0.5, 0.5, (N1, n))
    table = write_u_l_table(tmp_path / "u_l.bin", u_compiled + delta)
    (tmp_path / "loader.c").write_text(LOADER)
    exe = tmp_path / "loader"
    cc = find_compiler()
    sources = [str(out / s) for s in ("rcopt_controller.c", "rcopt_controller_casadi.c",
                                      "rcopt_controller_data.c")]
    subprocess.run([cc, "-std=c99", "-O2", "-I", str(out), "-o", str(exe),
                    str(tmp_path / "loader.c"), *sources, "-lm"], check=True)
    run = subprocess.run([str(exe), str(table), "500"], capture_output=True, text=True,
                         check=True)
    rows = np.array([[float(x) for x in line.split()] for line in run.stdout.splitlines()])
    k, j = rows[:, 0].astype(int), rows[:, 1].astype(int)
    assert len(rows) == n * len(range(0, N1, 500)) and k[-1] == 6000
    np.testing.assert_array_equal(rows[:, 3], (u_compiled + delta)[k, j])  # bit for bit
    np.testing.assert_allclose(rows[:, 2], delta[k, j], rtol=0, atol=1e-12)
    # a file of the wrong size is refused by the loader's size check
    short = write_u_l_table(tmp_path / "short.bin", (u_compiled + delta)[:-1])
    bad = subprocess.run([str(exe), str(short), "500"], capture_output=True, text=True)
    assert bad.returncode == 3


def test_state_of_table_gives_back_the_table():
    """For the scaled PD law the state is w = M^-1 u_l (checked by its own learning input),
    for the torque law u_l itself; another object is refused by name."""
    rng = np.random.default_rng(4)
    A = rng.standard_normal((5, 2, 2))
    M = A @ A.transpose(0, 2, 1) + 2 * np.eye(2)  # SPD per sample
    scaled = PDLaw(ilc=AnticipatoryILC(form="scaled", kp=[3.0, 2.0], kd=[0.1, 0.1], delta=1,
                                       sample_time_s=1e-3, M_ref=M))
    u = rng.standard_normal((5, 2))
    w = state_of_table(scaled, u)
    np.testing.assert_allclose(scaled.learning_input(w), u, rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(w - u)) > 1e-3  # not u_l itself
    torque = PDLaw(ilc=AnticipatoryILC(form="torque", kp=[3.0, 2.0], kd=[0.0, 0.0], delta=0,
                                       sample_time_s=1e-3))
    np.testing.assert_array_equal(torque.learning_input(state_of_table(torque, u)), u)
    with pytest.raises(InputError, match="state_of_table got a str"):
        state_of_table("pd", u)


def test_trial_log_is_four_tables_in_order(tmp_path):
    rng = np.random.default_rng(5)
    parts = [rng.standard_normal((4, 3)) for _ in range(4)]
    p = tmp_path / "trial.bin"
    p.write_bytes(b"".join(u_l_table_bytes(x) for x in parts))
    trial = read_trial_log(p, 4, 3)
    for name, x in zip(("e", "de", "u_l", "tau_hat"), parts, strict=True):
        np.testing.assert_array_equal(getattr(trial, name), x)
    with pytest.raises(InputError, match="384 bytes; expected 512"):
        read_trial_log(p, 4, 4)
