/* jack_core.h - simplified pneumatic jack (paper eq. 29), SI units throughout.
 *
 * State x = [p_P, p_N, v, y]  (Pa, Pa, m/s, m), y = 0 at mid-stroke, y > 0 grows chamber P.
 *
 *   dp_P/dt = k/V_P(y) * ( r*T*qm(u_P, p_P) - S*p_P*v )      V_P = V0 + S*y
 *   dp_N/dt = k/V_N(y) * ( r*T*qm(u_N, p_N) + S*p_N*v )      V_N = V0 - S*y
 *   dv/dt   = ( S*(p_P - p_N) - b_v*v - K_r*y ) / M
 *   dy/dt   = v
 *
 * End stops at +-y_max are a clamp: the model rests against a stop (v = 0, a = 0) while the net
 * force pushes into it; crossing a stop resets y to the stop and the outward velocity to zero.
 *
 * Valve (one three-way servodistributor per chamber), ISO 6358-like, see jack_qm().
 */
#ifndef JACK_CORE_H
#define JACK_CORE_H

typedef struct {
    double M;       /* moving mass [kg] */
    double p_s;     /* supply pressure, absolute [Pa] */
    double p_e;     /* exhaust pressure, absolute [Pa] */
    double b_v;     /* viscous friction [N s/m] */
    double K_r;     /* spring rate [N/m] */
    /* fixed constants (set by jack_default_params) */
    double S;       /* piston area [m2] */
    double V0;      /* chamber volume at y = 0 [m3] */
    double k;       /* polytropic index [-] */
    double r;       /* gas constant [J/(kg K)] */
    double T;       /* gas temperature [K] */
    double C_max;   /* sonic conductance at |u| = u_max [m3/(s Pa)] */
    double b_crit;  /* critical pressure ratio [-] */
    double pr_lam;  /* pressure ratio above which the flow law is linear (laminar) [-] */
    double C_leak;  /* leakage conductance, supply->chamber and chamber->exhaust [m3/(s Pa)] */
    double rho0;    /* ISO 6358 reference density [kg/m3] */
    double u_max;   /* valve input saturation [V] */
    double y_max;   /* end stop [m] */
} JackParams;

void   jack_default_params(JackParams *P);
/* signed mass flow [kg/s] INTO a chamber at pressure p [Pa] for valve voltage u [V] */
double jack_qm(const JackParams *P, double u, double p);
/* pressure [Pa] where supply leakage in = exhaust leakage out at u = 0 */
double jack_null_pressure(const JackParams *P);
/* acceleration [m/s2] including the end-stop rest condition */
double jack_accel(const JackParams *P, const double x[4]);
void   jack_rhs(const JackParams *P, const double x[4], double u_P, double u_N, double dx[4]);
/* clamp to the end stops; returns 1 if the state was changed */
int    jack_clamp(const JackParams *P, double x[4]);
/* n RK4 sub-steps of size h/n with u held */
void   jack_rk4(const JackParams *P, double x[4], double u_P, double u_N, double h, int n);

#endif
