/* vendor_controller.c - a discrete state-feedback controller "exported from Simulink".
 *
 * Law (paper eq. 36 with an explicit negative-feedback sign; SI inside):
 *     u = -( K_y*(y - y_d) + K_v*v + K_a*a ),   cmd.u = clamp(u, -u_sat, +u_sat)
 * with y = meas.y*1e-3 [m], y_d = ref.y*1e-3 [m], v = meas.v*1e-3 [m/s], a = meas.a [m/s2].
 * So y above the reference gives a negative command (the vendor jack moves towards negative y for
 * u_P = -u_N < 0).
 *
 * Timing (zero-order hold, no direct feedthrough): exitInitializationMode computes cmd.u from the
 * inputs set at that time; doStep(t_k, h) samples the inputs as set before the call, computes u_k
 * and holds it in cmd.u until the next doStep. Setting inputs between steps does not change cmd.u.
 */
#include <math.h>
#include "fmu_model.h"

static void control(ModelInstance *m)
{
    double e = (m->r[VR_meas_y] - m->r[VR_ref_y]) * 1e-3;
    double v = m->r[VR_meas_v] * 1e-3;
    double a = m->r[VR_meas_a];
    double u = -(m->r[VR_K_y] * e + m->r[VR_K_v] * v + m->r[VR_K_a] * a);
    double s = m->r[VR_u_sat];
    if (u > s) u = s;
    if (u < -s) u = -s;
    m->r[VR_cmd_u] = u;
}

int model_initialize(ModelInstance *m)
{
    if (!(m->r[VR_u_sat] > 0.0)) {
        model_log(m, 1, "parameter u_sat must be > 0 V (got %g)", m->r[VR_u_sat]);
        return -1;
    }
    control(m);
    return 0;
}

void model_evaluate(ModelInstance *m) { (void)m; }   /* output is held between steps */
void model_event_indicators(ModelInstance *m, double z[]) { (void)m; (void)z; }
int model_event_update(ModelInstance *m) { (void)m; return 0; }

int model_do_step(ModelInstance *m, double t, double h)
{
    (void)t; (void)h;
    control(m);
    if (!isfinite(m->r[VR_cmd_u])) {
        model_log(m, 1, "doStep at t = %g s: cmd.u is not finite (check the inputs)", t);
        return -1;
    }
    return 0;
}
