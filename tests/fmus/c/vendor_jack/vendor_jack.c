/* vendor_jack.c - "vendor export" of the simplified jack (paper eq. 29): the glue between the
 * FMU's own variables (mm, mm/s, bar, V, ...) and the SI model core in jack/jack_core.c.
 *
 * Built three ways by tests/fmus/build_c.py:
 *   vendor_jack            FMI 2.0 / 3.0, ME + CS
 *   crash  (-DFAULT_CRASH) FMI 2.0 CS, doStep calls abort() once t >= crash_at
 *   hang   (-DFAULT_HANG)  FMI 2.0 CS, doStep blocks forever once t >= hang_at
 *
 * Initial pressures: both chambers start at the null-leakage equilibrium p0, the pressure where
 * the supply leak into a chamber equals its leak to exhaust at u = 0 (equal leak conductances of
 * 1 % of C_max on both ports, ISO 6358 law with b = 0.3). With 7 / 1 bar this is p0 = 5.30 bar abs:
 * the exhaust-side leak is choked while the supply-side leak is subsonic, so p0 is above the
 * arithmetic mean. It is computed in C by bisection (jack_null_pressure).
 *
 * CS: RK4 with sub-steps of at most 0.1 ms (10 per 1 ms step), inputs held over the step.
 * ME: states (chamberP.p [bar], chamberN.p [bar], jack.v_piston [mm/s], jack.x_piston [mm]);
 *     two event indicators for the end stops (+-25 mm); at an event the position is clamped to
 *     the stop and the outward velocity is set to zero.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdlib.h>
#include <unistd.h>
#include "fmu_model.h"
#include "jack_core.h"

#define MM 1e-3          /* m per mm */
#define BAR 1e5          /* Pa per bar */
#define SUBSTEP 1e-4     /* maximal RK4 sub-step [s] */
#define STOP_EPS_MM 1e-4 /* event indicator hysteresis [mm] */

static void get_params(const ModelInstance *m, JackParams *P)
{
    jack_default_params(P);
    P->M = m->r[VR_load_mass];
    P->p_s = m->r[VR_supply_p] * BAR;
    P->p_e = m->r[VR_exhaust_p] * BAR;
    P->b_v = m->r[VR_friction_b_v];
    P->K_r = m->r[VR_spring_K];
}

static void get_x(const ModelInstance *m, double x[4])
{
    x[0] = m->r[VR_chamberP_p] * BAR;
    x[1] = m->r[VR_chamberN_p] * BAR;
    x[2] = m->r[VR_jack_v_piston] * MM;
    x[3] = m->r[VR_jack_x_piston] * MM;
}

static void put_x(ModelInstance *m, const double x[4])
{
    m->r[VR_chamberP_p] = x[0] / BAR;
    m->r[VR_chamberN_p] = x[1] / BAR;
    m->r[VR_jack_v_piston] = x[2] / MM;
    m->r[VR_jack_x_piston] = x[3] / MM;
}

int model_initialize(ModelInstance *m)
{
    JackParams P;
    double x[4], p0;
    get_params(m, &P);
    if (!(P.M > 0.0)) {
        model_log(m, 1, "parameter load.mass must be > 0 kg (got %g)", P.M);
        return -1;
    }
    if (!(P.p_e > 0.0)) {
        model_log(m, 1, "parameter exhaust.p must be > 0 bar (got %g)", m->r[VR_exhaust_p]);
        return -1;
    }
    if (!(P.p_s > P.p_e)) {
        model_log(m, 1, "parameter supply.p (%g bar) must be above exhaust.p (%g bar)",
                  m->r[VR_supply_p], m->r[VR_exhaust_p]);
        return -1;
    }
    if (!(P.b_v >= 0.0)) {
        model_log(m, 1, "parameter friction.b_v must be >= 0 N.s/m (got %g)", P.b_v);
        return -1;
    }
    if (!(P.K_r >= 0.0)) {
        model_log(m, 1, "parameter spring.K must be >= 0 N/m (got %g)", P.K_r);
        return -1;
    }
    if (!(fabs(m->r[VR_x0]) <= P.y_max / MM)) {
        model_log(m, 1, "parameter x0 must be within the stroke [-25, 25] mm (got %g)", m->r[VR_x0]);
        return -1;
    }
#ifdef FAULT_CRASH
    model_log(m, 0, "crash FMU: doStep will call abort() once t >= crash_at = %g s", m->r[VR_crash_at]);
#endif
#ifdef FAULT_HANG
    model_log(m, 0, "hang FMU: doStep will block forever once t >= hang_at = %g s", m->r[VR_hang_at]);
#endif
    p0 = jack_null_pressure(&P);
    x[0] = p0;
    x[1] = p0;
    x[2] = 0.0;
    x[3] = m->r[VR_x0] * MM;
    put_x(m, x);
    m->mode = 0;
    model_log(m, 0, "initialized: p0 = %.6g bar (null-leakage equilibrium), x0 = %g mm", p0 / BAR, m->r[VR_x0]);
    return 0;
}

void model_evaluate(ModelInstance *m)
{
    JackParams P;
    double x[4], dx[4];
    get_params(m, &P);
    get_x(m, x);
    jack_rhs(&P, x, m->r[VR_valveP_u], m->r[VR_valveN_u], dx);
    m->r[VR_jack_a_piston] = dx[2];
    m->r[VR_jack_F] = P.S * (x[0] - x[1]);
#ifdef VR_der_chamberP_p
    m->r[VR_der_chamberP_p] = dx[0] / BAR;
    m->r[VR_der_chamberN_p] = dx[1] / BAR;
    m->r[VR_der_jack_v_piston] = dx[2] / MM;
#endif
}

void model_event_indicators(ModelInstance *m, double z[])
{
#if NZ == 2
    double y = m->r[VR_jack_x_piston];
    z[0] = 25.0 + STOP_EPS_MM - y;   /* > 0 while below the upper stop */
    z[1] = y + 25.0 + STOP_EPS_MM;   /* > 0 while above the lower stop */
#else
    (void)m; (void)z;
#endif
}

int model_event_update(ModelInstance *m)
{
    JackParams P;
    double x[4];
    get_params(m, &P);
    get_x(m, x);
    if (!jack_clamp(&P, x)) return 0;
    put_x(m, x);
    model_log(m, 0, "end stop reached at t = %.9g s (x = %g mm)", m->time, x[3] / MM);
    return 1;
}

int model_do_step(ModelInstance *m, double t, double h)
{
    JackParams P;
    double x[4];
    int n, i;
#ifdef FAULT_CRASH
    if (t >= m->r[VR_crash_at] - 1e-12) {
        model_log(m, 1, "crash FMU: calling abort() at t = %g s", t);
        abort();
    }
#endif
#ifdef FAULT_HANG
    if (t >= m->r[VR_hang_at] - 1e-12) {
        model_log(m, 1, "hang FMU: blocking forever at t = %g s", t);
        for (;;) pause();
    }
#endif
    get_params(m, &P);
    get_x(m, x);
    n = (int)ceil(h / SUBSTEP - 1e-9);
    if (n < 1) n = 1;
    jack_rk4(&P, x, m->r[VR_valveP_u], m->r[VR_valveN_u], h, n);
    for (i = 0; i < 4; i++) {
        if (!isfinite(x[i])) {
            model_log(m, 1, "doStep at t = %g s: state %d is not finite (unstable?)", t, i);
            return -1;
        }
    }
    put_x(m, x);
    return 0;
}
