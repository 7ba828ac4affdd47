"""Dynamic part of the servodistributors (paper eq. 22).

Each servodistributor's spool position, expressed in volts (u_eff), follows the second-order law

    F(s) = omega_ns^2 / (s^2 + 2*zeta_s*omega_ns*s + omega_ns^2)             (eq. 22)

driven by the input voltage saturated at +-u_max:

    d(u_eff)/dt = w
    dw/dt       = omega_ns^2 * (u_sat - u_eff) - 2*zeta_s*omega_ns*w

u_eff then selects the flow through the static table (flow_table.py).
"""
from __future__ import annotations

from ._jit import njit


@njit(inline="always")
def saturate(u, u_max):
    """Input voltage u [V] saturated at +-u_max [V]; NaN inputs give 0."""
    if u > u_max:
        return u_max
    if u < -u_max:
        return -u_max
    if u != u:
        return 0.0
    return u


@njit(inline="always")
def spool_rhs(u_eff, w, u_sat, omega, zeta):
    """Time derivatives (d u_eff/dt [V/s], dw/dt [V/s^2]) of the spool (eq. 22)."""
    return w, omega * omega * (u_sat - u_eff) - 2.0 * zeta * omega * w
