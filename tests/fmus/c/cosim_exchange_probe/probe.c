/* probe.c - the master's exchange-semantics probe: answers known by hand.
 *
 * Over a communication step [t, t+h] the inputs are held (zero-order hold), and
 *     y(t+h) = y(t) + h (u_P + drift),   v = u_P + drift,   p_P = p_level,   u_seen = u_P,
 *     F_seen = F_ext.
 * Outputs change only in doStep, so a tunable parameter or an input set at t_k shows in the
 * outputs read at t_{k+1}. drift and p_level are tunable (settable between steps); y0 is fixed.
 * fail_at, nan_at, negp_at make a step ending after that time fail, give y = NaN, or p_P = -1.
 */
#include <math.h>
#include "fmu_model.h"

int model_initialize(ModelInstance *m)
{
    m->r[VR_y] = m->r[VR_y0];
    m->r[VR_v] = 0.0;
    m->r[VR_a] = 0.0;
    m->r[VR_p_P] = m->r[VR_p_level];
    m->r[VR_p_N] = 1e5;
    m->r[VR_T_P] = 293.15;
    m->r[VR_T_N] = 293.15;
    m->r[VR_u_seen] = 0.0;
    m->r[VR_F_seen] = 0.0;
    return 0;
}

void model_evaluate(ModelInstance *m) { (void)m; }   /* outputs are held between steps */
void model_event_indicators(ModelInstance *m, double z[]) { (void)m; (void)z; }
int model_event_update(ModelInstance *m) { (void)m; return 0; }

int model_do_step(ModelInstance *m, double t, double h)
{
    double *r = m->r;
    double t_next = t + h;
    if (t_next > r[VR_fail_at] + 1e-12) {
        model_log(m, 1, "probe: failing on purpose at t=%g", t);
        return -1;
    }
    r[VR_u_seen] = r[VR_u_P];
    r[VR_F_seen] = r[VR_F_ext];
    r[VR_y] = r[VR_y] + h * (r[VR_u_P] + r[VR_drift]);
    r[VR_v] = r[VR_u_P] + r[VR_drift];
    r[VR_p_P] = r[VR_p_level];
    if (t_next > r[VR_nan_at] + 1e-12) r[VR_y] = NAN;
    if (t_next > r[VR_negp_at] + 1e-12) r[VR_p_P] = -1.0;
    return 0;
}
