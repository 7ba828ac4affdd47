"""Pneumatic chambers P and N: pressure and temperature dynamics (paper eq. 23, 24), and the
leaks of a seal fault.

For X = P or N, with volume V_X [m3], its rate dV_X/dt [m3/s], inflow qm_in [kg/s] at the supply
temperature T_r, outflow qm_out [kg/s] at the chamber temperature T_X, and inflow qm_x [kg/s] at
its own upstream temperature T_x (a leak from the other chamber; 0 in the paper):

    dp_X/dt = -gamma*p_X/V_X*dV_X/dt + gamma*r*T_r/V_X*qm_in - gamma*r*T_X/V_X*qm_out
              + (gamma - 1)/V_X*dQ_X/dt + gamma*r*T_x/V_X*qm_x                      (eq. 23)
    dT_X/dt = -(gamma - 1)*T_X/V_X*dV_X/dt + r*T_X/(p_X*V_X)*(gamma*T_r - T_X)*qm_in
              - r*T_X**2/(p_X*V_X)*(gamma - 1)*qm_out + (gamma - 1)*T_X/(p_X*V_X)*dQ_X/dt
              + r*T_X/(p_X*V_X)*(gamma*T_x - T_X)*qm_x
    dQ_X/dt = lambda*Sc_X*(T_cX - T_X)                                              (eq. 24)

This is the energy balance dU_X/dt = c_p*(T_r*qm_in + T_x*qm_x - T_X*qm_out) + dQ_X/dt
- p_X*dV_X/dt of the gas, U_X = c_v*m_X*T_X = p_X*V_X/(gamma - 1): a flow that enters carries the
enthalpy of where it comes from, a flow that leaves carries the chamber's.

Leaks (seal faults, tunable): ISO 6358 orifices (flow_table.orifice_flow, conductance C, critical
ratio b, laminar end near equal pressures) that flow from the higher pressure at its temperature:

* between the chambers (piston seal, C_leak_PN): q = orifice(p_P, T_P -> p_N) leaves P as outflow
  and enters N as qm_x at T_P, or the other way round when p_N > p_P;
* from each chamber to the atmosphere (rod seal, end cap, C_leak_P / C_leak_N), taken to be the
  exhaust's state as for the valve's exhaust port: outflow at T_X when p_X >= p_exhaust, else air
  drawn in at T_supply (qm_in).

Volumes (dead volume included; y = 0 at mid-stroke, y > 0 grows chamber P):

    V_P = V_dead + S*(stroke/2 + y),   V_N = V_dead + S*(stroke/2 - y)

Wall area in contact with the gas of a through-rod chamber whose equivalent length is L_X = V_X/S:
piston face and end cap (2*S) plus barrel and rod surfaces (pi*(D_bore + d_rod)*L_X):

    Sc_X(y) = 2*S + pi*(D_bore + d_rod)*V_X(y)/S
"""
from __future__ import annotations

import math

from ._jit import njit
from .flow_table import orifice_flow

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
def chamber_rhs(p_X, T_X, V_X, dV_X, qm_in, qm_out, T_r, T_c, lam, Sc_X, r, gamma, qm_x, T_x):
    """(dp_X/dt [Pa/s], dT_X/dt [K/s]) of one chamber (eq. 23 with eq. 24): inflow qm_in at T_r,
    outflow qm_out at T_X, inflow qm_x at T_x [kg/s, K]."""
    dQ_X = lam * Sc_X * (T_c - T_X)                                              # eq. 24
    dp_X = (-gamma * p_X * dV_X + gamma * r * T_r * qm_in - gamma * r * T_X * qm_out
            + (gamma - 1.0) * dQ_X + gamma * r * T_x * qm_x) / V_X               # eq. 23
    dT_X = (T_X / (p_X * V_X)) * (-(gamma - 1.0) * p_X * dV_X
                                  + r * (gamma * T_r - T_X) * qm_in
                                  - r * (gamma - 1.0) * T_X * qm_out
                                  + (gamma - 1.0) * dQ_X
                                  + r * (gamma * T_x - T_X) * qm_x)              # eq. 23
    return dp_X, dT_X


@njit(inline="always")
def leak_between(C, b, p_P, T_P, p_N, T_N):
    """(q_PN, q_NP) [kg/s], both >= 0, of the leak between the chambers (conductance C
    [m3/(s.Pa)], critical ratio b): q_PN flows from P to N at T_P, q_NP from N to P at T_N."""
    if p_P >= p_N:
        return orifice_flow(C, b, p_P, T_P, p_N), 0.0
    return 0.0, orifice_flow(C, b, p_N, T_N, p_P)


@njit(inline="always")
def leak_to_atmosphere(C, b, p_X, T_X, p_atm, T_atm):
    """(qm_in, qm_out) [kg/s], both >= 0, of a leak between a chamber at (p_X, T_X) and the
    atmosphere at (p_atm, T_atm): out at T_X when p_X >= p_atm, else in at T_atm."""
    if p_X >= p_atm:
        return 0.0, orifice_flow(C, b, p_X, T_X, p_atm)
    return orifice_flow(C, b, p_atm, T_atm, p_X), 0.0
