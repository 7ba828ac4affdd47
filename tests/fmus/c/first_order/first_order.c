/* first_order.c - dx/dt = (K*u - x)/tau, x(0) = x0; output x.
 * ME: one state x with derivative der(x).
 * CS: exact zero-order-hold discretisation, x <- K*u + (x - K*u)*exp(-h/tau), so for a constant
 *     input the CS result equals the analytic solution x(t) = K*u + (x0 - K*u)*exp(-t/tau).
 */
#include <math.h>
#include "fmu_model.h"

int model_initialize(ModelInstance *m)
{
    if (!(m->r[VR_tau] > 0.0)) {
        model_log(m, 1, "parameter tau must be > 0 s (got %g)", m->r[VR_tau]);
        return -1;
    }
    m->r[VR_x] = m->r[VR_x0];
    return 0;
}

void model_evaluate(ModelInstance *m)
{
    m->r[VR_der_x] = (m->r[VR_K] * m->r[VR_u] - m->r[VR_x]) / m->r[VR_tau];
}

void model_event_indicators(ModelInstance *m, double z[]) { (void)m; (void)z; }
int model_event_update(ModelInstance *m) { (void)m; return 0; }

int model_do_step(ModelInstance *m, double t, double h)
{
    double xs = m->r[VR_K] * m->r[VR_u];
    (void)t;
    m->r[VR_x] = xs + (m->r[VR_x] - xs) * exp(-h / m->r[VR_tau]);
    return 0;
}
