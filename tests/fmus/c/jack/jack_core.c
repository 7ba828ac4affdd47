/* jack_core.c - see jack_core.h */
#include <math.h>
#include "jack_core.h"

void jack_default_params(JackParams *P)
{
    P->M = 0.8;
    P->p_s = 7e5;
    P->p_e = 1e5;
    P->b_v = 100.0;
    P->K_r = 75000.0;
    P->S = 2.916e-3;
    P->V0 = 1e-5 + 2.916e-3 * 0.025;
    P->k = 1.2;
    P->r = 287.0;
    P->T = 293.15;
    P->C_max = 2.2e-8;
    P->b_crit = 0.3;
    P->pr_lam = 0.999;
    P->C_leak = 0.01 * 2.2e-8;     /* 1 % of C_max on each port */
    P->rho0 = 1.185;
    P->u_max = 10.0;
    P->y_max = 0.025;
}

/* ISO 6358 flow function of the pressure ratio pr = p_down / p_up in [0, 1] */
static double iso_psi(const JackParams *P, double pr)
{
    double b = P->b_crit, q;
    if (pr <= b) return 1.0;
    if (pr > P->pr_lam) {
        /* linear (laminar) near pr = 1, continuous with the subsonic law at pr_lam */
        q = (P->pr_lam - b) / (1.0 - b);
        return sqrt(1.0 - q * q) * (1.0 - pr) / (1.0 - P->pr_lam);
    }
    q = (pr - b) / (1.0 - b);
    return sqrt(1.0 - q * q);
}

/* signed mass flow from port a to port b through conductance C (T_up = T = ISO reference T) */
static double orifice(const JackParams *P, double C, double p_a, double p_b)
{
    if (C <= 0.0) return 0.0;
    if (p_a >= p_b) {
        if (p_a <= 0.0) return 0.0;
        return C * p_a * P->rho0 * iso_psi(P, p_b / p_a);
    }
    if (p_b <= 0.0) return 0.0;
    return -C * p_b * P->rho0 * iso_psi(P, p_a / p_b);
}

double jack_qm(const JackParams *P, double u, double p)
{
    double q, C;
    if (u > P->u_max) u = P->u_max;
    if (u < -P->u_max) u = -P->u_max;
    C = P->C_max * fabs(u) / P->u_max;
    q = orifice(P, P->C_leak, P->p_s, p) - orifice(P, P->C_leak, p, P->p_e);
    if (u > 0.0) q += orifice(P, C, P->p_s, p);
    else if (u < 0.0) q -= orifice(P, C, p, P->p_e);
    return q;
}

double jack_null_pressure(const JackParams *P)
{
    double lo = P->p_e, hi = P->p_s, mid = 0.5 * (lo + hi);
    int i;
    for (i = 0; i < 200; i++) {           /* jack_qm(0, p) decreases with p */
        mid = 0.5 * (lo + hi);
        if (jack_qm(P, 0.0, mid) > 0.0) lo = mid; else hi = mid;
    }
    return mid;
}

double jack_accel(const JackParams *P, const double x[4])
{
    double v = x[2], y = x[3];
    double a = (P->S * (x[0] - x[1]) - P->b_v * v - P->K_r * y) / P->M;
    if (y >= P->y_max && v <= 0.0 && a > 0.0) a = 0.0;      /* resting on the upper stop */
    if (y <= -P->y_max && v >= 0.0 && a < 0.0) a = 0.0;     /* resting on the lower stop */
    return a;
}

void jack_rhs(const JackParams *P, const double x[4], double u_P, double u_N, double dx[4])
{
    double y = x[3], v = x[2];
    double VP = P->V0 + P->S * y, VN = P->V0 - P->S * y;
    double rT = P->r * P->T;
    dx[0] = P->k / VP * (rT * jack_qm(P, u_P, x[0]) - P->S * x[0] * v);
    dx[1] = P->k / VN * (rT * jack_qm(P, u_N, x[1]) + P->S * x[1] * v);
    dx[2] = jack_accel(P, x);
    dx[3] = v;
}

int jack_clamp(const JackParams *P, double x[4])
{
    int changed = 0;
    if (x[3] > P->y_max)  { x[3] = P->y_max;  changed = 1; if (x[2] > 0.0) x[2] = 0.0; }
    if (x[3] < -P->y_max) { x[3] = -P->y_max; changed = 1; if (x[2] < 0.0) x[2] = 0.0; }
    return changed;
}

void jack_rk4(const JackParams *P, double x[4], double u_P, double u_N, double h, int n)
{
    double k1[4], k2[4], k3[4], k4[4], xt[4], dt = h / n;
    int s, i;
    for (s = 0; s < n; s++) {
        jack_rhs(P, x, u_P, u_N, k1);
        for (i = 0; i < 4; i++) xt[i] = x[i] + 0.5 * dt * k1[i];
        jack_rhs(P, xt, u_P, u_N, k2);
        for (i = 0; i < 4; i++) xt[i] = x[i] + 0.5 * dt * k2[i];
        jack_rhs(P, xt, u_P, u_N, k3);
        for (i = 0; i < 4; i++) xt[i] = x[i] + dt * k3[i];
        jack_rhs(P, xt, u_P, u_N, k4);
        for (i = 0; i < 4; i++) x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        jack_clamp(P, x);
    }
}
