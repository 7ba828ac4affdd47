"""Pneumatic chambers P and N: pressure and temperature dynamics (paper eq. 23, 24).

For X = P or N, with volume V_X [m3], its rate dV_X/dt [m3/s], inflow qm_in [kg/s] at the supply
temperature T_r and outflow qm_out [kg/s] at the chamber temperature T_X:

    dp_X/dt = -gamma*p_X/V_X*dV_X/dt + gamma*r*T_r/V_X*qm_in - gamma*r*T_X/V_X*qm_out
              + (gamma - 1)/V_X*dQ_X/dt                                              (eq. 23)
    dT_X/dt = -(gamma - 1)*T_X/V_X*dV_X/dt + r*T_X/(p_X*V_X)*(gamma*T_r - T_X)*qm_in
              - r*T_X**2/(p_X*V_X)*(gamma - 1)*qm_out + (gamma - 1)*T_X/(p_X*V_X)*dQ_X/dt
    dQ_X/dt = lambda*Sc_X*(T_cX - T_X)                                              (eq. 24)

Volumes (dead volume included; y = 0 at mid-stroke, y > 0 grows chamber P):

    V_P = V_dead + S*(stroke/2 + y),   V_N = V_dead + S*(stroke/2 - y)

Wall area in contact with the gas of a through-rod chamber whose equivalent length is L_X = V_X/S:
piston face and end cap (2*S) plus barrel and rod surfaces (pi*(D_bore + d_rod)*L_X):

    Sc_X(y) = 2*S + pi*(D_bore + d_rod)*V_X(y)/S
"""
from __future__ import annotations

import math

from ._jit import njit

V_MIN = 1e-9  # m3, floor on a chamber volume (guards deep end-stop penetration)


@njit(inline="always")
def volumes(y, S, stroke, V_dead):
    """(V_P, V_N) [m3] at position y [m]."""
    V_P = V_dead + S * (0.5 * stroke + y)
    V_N = V_dead + S * (0.5 * stroke - y)
    if V_P < V_MIN:
        V_P = V_MIN
    if V_N < V_MIN:
        V_N = V_MIN
    return V_P, V_N


@njit(inline="always")
def wall_area(V_X, S, D_bore, d_rod):
    """Sc_X [m2]: gas-wall contact area of a chamber of volume V_X [m3]."""
    return 2.0 * S + math.pi * (D_bore + d_rod) * V_X / S


@njit(inline="always")
def chamber_rhs(p_X, T_X, V_X, dV_X, qm_in, qm_out, T_r, T_c, lam, Sc_X, r, gamma):
    """(dp_X/dt [Pa/s], dT_X/dt [K/s]) of one chamber (eq. 23 with eq. 24)."""
    dQ_X = lam * Sc_X * (T_c - T_X)                                              # eq. 24
    dp_X = (-gamma * p_X * dV_X + gamma * r * T_r * qm_in - gamma * r * T_X * qm_out
            + (gamma - 1.0) * dQ_X) / V_X                                        # eq. 23
    dT_X = (T_X / (p_X * V_X)) * (-(gamma - 1.0) * p_X * dV_X
                                  + r * (gamma * T_r - T_X) * qm_in
                                  - r * (gamma - 1.0) * T_X * qm_out
                                  + (gamma - 1.0) * dQ_X)                        # eq. 23
    return dp_X, dT_X
