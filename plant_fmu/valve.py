"""Dynamic part of the servodistributors (paper eq. 22).

Each servodistributor's spool position, expressed in volts (u_eff), follows the second-order law

    F(s) = omega_ns^2 / (s^2 + 2*zeta_s*omega_ns*s + omega_ns^2)             (eq. 22)

driven by the input voltage saturated at +-u_max:

    d(u_eff)/dt = w
    dw/dt       = omega_ns^2 * (u_sat - u_eff) - 2*zeta_s*omega_ns*w

u_eff then selects the flow through the static table (flow_table.py).

Two faults act on a servodistributor (tunable parameters, so they can start mid-run):

* **Gain loss** (loss of effectiveness, ``valve_gain`` k_v in [0, 1], 1 = healthy): the spool
  follows k_v*u_sat instead of u_sat, as with a weakened solenoid or driver. The flow gain drops at
  every voltage and full opening is no longer reached; the null leakage is unchanged.

      dw/dt = omega_ns^2 * (k_v*u_sat - u_eff) - 2*zeta_s*omega_ns*w

* **Stuck spool** (``valve_stuck`` = 1): the spool seizes where it is. Its rate w is set to 0 at
  the communication point where the fault is on (do_step), and d(u_eff)/dt = dw/dt = 0 while it
  lasts; the flow keeps following that opening and the chamber pressure. Released (0), the spool
  moves again from rest.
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


@njit(inline="always")
def servodistributor_rhs(u_eff, w, u_sat, omega, zeta, gain, stuck):
    """(d u_eff/dt, dw/dt) of a spool with its faults: gain loss k_v = gain on the command, and a
    stuck spool (stuck != 0) that does not move."""
    if stuck != 0.0:
        return 0.0, 0.0
    return spool_rhs(u_eff, w, gain * u_sat, omega, zeta)
