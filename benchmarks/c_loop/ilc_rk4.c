/*
 * Hand-written C99 baseline for the rcopt ILC speed benchmark.
 *
 * Same workload as benchmarks/ilc_numpy_rk4.py (the accuracy oracle):
 * 2-link planar arm with point masses (true m1 = 5, m2 = 3; nominal 5.5, 2.7;
 * l1 = l2 = 1, g = 9.81), tanh friction, time-periodic disturbance,
 * computed-torque feedback on the nominal model (Kp = 100, Kd = 20),
 * disturbance observer (X = 20, L = X Mn^-1), ZOH learning torque u_l updated
 * with u_l += Mn(q_r(t_k)) (5 e(t_k+10) + 0.5 edot(t_k+10)), RK4 with
 * h = 1 ms over 4000 steps, 6 states x = [q, qd, z].
 *
 * Build: gcc -O2 -std=c99 -o ilc_rk4 ilc_rk4.c -lm
 * Usage: ./ilc_rk4 [n_trials]      (default 80)
 * Prints ONE JSON line: wall_s, per_step_ns, n_trials, rms_per_trial.
 * Timing (clock_gettime CLOCK_MONOTONIC) covers all trials, including the
 * learning updates, but not the reference pre-computation or printing.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define N_STEPS 4000
#define N_SAMPLES (N_STEPS + 1)
#define MAX_TRIALS 100000

static const double M1_TRUE = 5.0, M2_TRUE = 3.0;
static const double M1_NOM = 5.5, M2_NOM = 2.7;
static const double L1 = 1.0, L2 = 1.0;
static const double GRAV = 9.81;
static const double FRICTION_GAIN = 0.5, FRICTION_VEL = 0.01;
static const double KP = 100.0, KD = 20.0, X_OBS = 20.0;
static const double LEARN_KP = 5.0, LEARN_KD = 0.5;
#define LEAD 10
static const double H = 1e-3;
static const double Q_GOAL[2] = {1.0, -0.8};
static const double T_MOVE = 2.0;

static double u_l[N_SAMPLES][2];
static double u_new[N_SAMPLES][2];
static double xs[N_SAMPLES][6];
static double q_ref[N_SAMPLES][2];
static double qd_ref[N_SAMPLES][2];
static double e_s[N_SAMPLES][2];
static double edot_s[N_SAMPLES][2];

static void mass_matrix(const double q[2], double m1, double m2, double M[2][2])
{
    double c2 = cos(q[1]);
    double m12 = m2 * L2 * L2 + m2 * L1 * L2 * c2;
    M[0][0] = (m1 + m2) * L1 * L1 + m2 * L2 * L2 + 2.0 * m2 * L1 * L2 * c2;
    M[0][1] = m12;
    M[1][0] = m12;
    M[1][1] = m2 * L2 * L2;
}

/* C(q, qd) qd */
static void coriolis_times_qd(const double q[2], const double qd[2], double m2, double out[2])
{
    double hh = m2 * L1 * L2 * sin(q[1]);
    out[0] = hh * (-qd[1]) * qd[0] + hh * (-(qd[0] + qd[1])) * qd[1];
    out[1] = hh * qd[0] * qd[0];
}

static void gravity_vector(const double q[2], double m1, double m2, double g[2])
{
    double c1 = cos(q[0]);
    double c12 = cos(q[0] + q[1]);
    g[0] = (m1 + m2) * GRAV * L1 * c1 + m2 * GRAV * L2 * c12;
    g[1] = m2 * GRAV * L2 * c12;
}

static void solve2(const double A[2][2], const double b[2], double x[2])
{
    double det = A[0][0] * A[1][1] - A[0][1] * A[1][0];
    x[0] = (A[1][1] * b[0] - A[0][1] * b[1]) / det;
    x[1] = (A[0][0] * b[1] - A[1][0] * b[0]) / det;
}

static void reference(double t, double qr[2], double qdr[2], double qddr[2])
{
    double u, sign, offset;
    if (t <= T_MOVE) {
        u = t / T_MOVE;
        sign = 1.0;
        offset = 0.0;
    } else {
        u = (t - T_MOVE) / T_MOVE;
        sign = -1.0;
        offset = 1.0;
    }
    if (u < 0.0) u = 0.0;
    if (u > 1.0) u = 1.0;
    double u2 = u * u, u3 = u2 * u, u4 = u3 * u, u5 = u4 * u;
    double s = 10.0 * u3 - 15.0 * u4 + 6.0 * u5;
    double ds = (30.0 * u2 - 60.0 * u3 + 30.0 * u4) / T_MOVE;
    double dds = (60.0 * u - 180.0 * u2 + 120.0 * u3) / (T_MOVE * T_MOVE);
    for (int j = 0; j < 2; ++j) {
        qr[j] = Q_GOAL[j] * (offset + sign * s);
        qdr[j] = Q_GOAL[j] * (sign * ds);
        qddr[j] = Q_GOAL[j] * (sign * dds);
    }
}

static void rhs(double t, const double x[6], const double ul[2], double dx[6])
{
    const double *q = x, *qd = x + 2, *z = x + 4;
    double qr[2], qdr[2], qddr[2];
    reference(t, qr, qdr, qddr);

    /* controller on the nominal model */
    double Mn[2][2], cqn[2], gn[2];
    mass_matrix(q, M1_NOM, M2_NOM, Mn);
    coriolis_times_qd(q, qd, M2_NOM, cqn);
    gravity_vector(q, M1_NOM, M2_NOM, gn);
    double a[2], tau[2], r[2], w[2];
    for (int j = 0; j < 2; ++j)
        a[j] = qddr[j] + KD * (qdr[j] - qd[j]) + KP * (qr[j] - q[j]);
    for (int j = 0; j < 2; ++j) {
        double ub = Mn[j][0] * a[0] + Mn[j][1] * a[1] + cqn[j] + gn[j];
        double tau_hat = z[j] + X_OBS * qd[j];
        tau[j] = ub + ul[j] - tau_hat;
    }
    /* zdot = -L z + L (Cn qd + gn - tau - X qd) = X Mn^-1 (Cn qd + gn - tau - X qd - z) */
    for (int j = 0; j < 2; ++j)
        r[j] = cqn[j] + gn[j] - tau[j] - X_OBS * qd[j] - z[j];
    solve2((const double (*)[2])Mn, r, w);

    /* true plant */
    double M[2][2], cq[2], g[2], rhs_p[2], qdd[2];
    mass_matrix(q, M1_TRUE, M2_TRUE, M);
    coriolis_times_qd(q, qd, M2_TRUE, cq);
    gravity_vector(q, M1_TRUE, M2_TRUE, g);
    const double PI = 3.14159265358979323846;
    double d0 = 2.0 * sin(2.0 * PI * 0.5 * t) + 1.0;
    double d1 = 1.5 * cos(2.0 * PI * 0.7 * t);
    rhs_p[0] = tau[0] - cq[0] - g[0] - FRICTION_GAIN * tanh(qd[0] / FRICTION_VEL) - d0;
    rhs_p[1] = tau[1] - cq[1] - g[1] - FRICTION_GAIN * tanh(qd[1] / FRICTION_VEL) - d1;
    solve2((const double (*)[2])M, rhs_p, qdd);

    dx[0] = qd[0];
    dx[1] = qd[1];
    dx[2] = qdd[0];
    dx[3] = qdd[1];
    dx[4] = X_OBS * w[0];
    dx[5] = X_OBS * w[1];
}

static void simulate_trial(void)
{
    double k1[6], k2[6], k3[6], k4[6], tmp[6];
    for (int i = 0; i < 6; ++i) xs[0][i] = 0.0;
    for (int k = 0; k < N_STEPS; ++k) {
        double tk = k * H;
        const double *xk = xs[k];
        const double *uk = u_l[k];
        rhs(tk, xk, uk, k1);
        for (int i = 0; i < 6; ++i) tmp[i] = xk[i] + 0.5 * H * k1[i];
        rhs(tk + 0.5 * H, tmp, uk, k2);
        for (int i = 0; i < 6; ++i) tmp[i] = xk[i] + 0.5 * H * k2[i];
        rhs(tk + 0.5 * H, tmp, uk, k3);
        for (int i = 0; i < 6; ++i) tmp[i] = xk[i] + H * k3[i];
        rhs(tk + H, tmp, uk, k4);
        for (int i = 0; i < 6; ++i)
            xs[k + 1][i] = xk[i] + (H / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

static double trial_rms_and_update(void)
{
    double acc = 0.0;
    for (int k = 0; k < N_SAMPLES; ++k) {
        for (int j = 0; j < 2; ++j) {
            e_s[k][j] = q_ref[k][j] - xs[k][j];
            edot_s[k][j] = qd_ref[k][j] - xs[k][2 + j];
        }
        acc += e_s[k][0] * e_s[k][0] + e_s[k][1] * e_s[k][1];
    }
    for (int k = 0; k < N_SAMPLES; ++k) {
        int kk = k + LEAD;
        if (kk > N_SAMPLES - 1) kk = N_SAMPLES - 1;
        double v[2], Mn[2][2];
        v[0] = LEARN_KP * e_s[kk][0] + LEARN_KD * edot_s[kk][0];
        v[1] = LEARN_KP * e_s[kk][1] + LEARN_KD * edot_s[kk][1];
        mass_matrix(q_ref[k], M1_NOM, M2_NOM, Mn);
        u_new[k][0] = u_l[k][0] + (Mn[0][0] * v[0] + Mn[0][1] * v[1]);
        u_new[k][1] = u_l[k][1] + (Mn[1][0] * v[0] + Mn[1][1] * v[1]);
    }
    for (int k = 0; k < N_SAMPLES; ++k) {
        u_l[k][0] = u_new[k][0];
        u_l[k][1] = u_new[k][1];
    }
    return sqrt(acc / N_SAMPLES);
}

int main(int argc, char **argv)
{
    long n_trials = 80;
    if (argc > 1) {
        char *end = NULL;
        n_trials = strtol(argv[1], &end, 10);
        if (end == argv[1] || *end != '\0' || n_trials < 1 || n_trials > MAX_TRIALS) {
            fprintf(stderr, "usage: %s [n_trials in 1..%d]\n", argv[0], MAX_TRIALS);
            return 2;
        }
    }
    double *rms = malloc((size_t)n_trials * sizeof(double));
    if (!rms) {
        fprintf(stderr, "out of memory\n");
        return 1;
    }
    for (int k = 0; k < N_SAMPLES; ++k) {
        double qddr[2];
        reference(k * H, q_ref[k], qd_ref[k], qddr);
        u_l[k][0] = 0.0;
        u_l[k][1] = 0.0;
    }

    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long i = 0; i < n_trials; ++i) {
        simulate_trial();
        rms[i] = trial_rms_and_update();
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double wall = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);

    printf("{\"baseline\": \"c_loop\", \"wall_s\": %.9g, \"per_step_ns\": %.9g, "
           "\"per_trial_s\": %.9g, \"n_trials\": %ld, \"n_steps_per_trial\": %d, "
           "\"rms_per_trial\": [",
           wall, wall / ((double)n_trials * N_STEPS) * 1e9, wall / (double)n_trials, n_trials,
           N_STEPS);
    for (long i = 0; i < n_trials; ++i) printf(i ? ", %.17g" : "%.17g", rms[i]);
    printf("]}\n");
    free(rms);
    return 0;
}
