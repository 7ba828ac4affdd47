"""Plant parameters: names, defaults (SI), units, descriptions, and their validation.

``DEFAULTS`` maps each FMU parameter name to ``(value, unit, description)``. The FMU exposes every
entry as an FMI parameter with that unit. ``pack(values)`` turns a name->value mapping into the flat
float64 array that the jitted integrator reads (indices ``I_<name>``).

This module is copied into the FMU's resources; it imports nothing from outside the package.
"""
from __future__ import annotations

import math

#: name -> (default value, unit, description). SI units throughout.
DEFAULTS: dict[str, tuple[float, str, str]] = {
    # --- mechanics (eq. 25)
    "M": (0.8, "kg", "moving mass of the carriage"),
    "K_spring": (75000.0, "N/m", "total spring rate, neutral at mid-stroke (K_r)"),
    "b_v": (100.0, "N.s/m", "viscous friction coefficient"),
    "F_static": (40.0, "N", "static (breakaway) friction force"),
    "F_coulomb": (30.0, "N", "Coulomb (sliding) friction force"),
    "v_stribeck": (0.005, "m/s", "Stribeck velocity"),
    "sigma0": (1.0e6, "N/m", "LuGre bristle stiffness"),
    "sigma1": (2000.0, "N.s/m", "LuGre bristle damping"),
    "K_stop": (1.0e8, "N/m", "end-stop contact stiffness"),
    "B_stop": (2.0e7, "N.s/m2", "end-stop Hunt-Crossley damping (force = penetration*(K_stop + B_stop*v))"),
    "y0": (0.0, "m", "initial position (y = 0 at mid-stroke)"),
    # --- geometry
    "S": (2.916e-3, "m2", "piston annular area, each side"),
    "stroke": (0.05, "m", "total stroke; end stops at +-stroke/2"),
    "D_bore": (0.063, "m", "bore (piston) diameter, for the wall area Sc(y)"),
    "d_rod": (0.016, "m", "rod diameter, for the wall area Sc(y)"),
    "V_dead": (1.0e-5, "m3", "dead volume of each chamber at its end of stroke"),
    # --- gas and chambers (eq. 23, 24)
    "p_supply": (7.0e5, "Pa", "supply pressure (absolute)"),
    "p_exhaust": (1.0e5, "Pa", "exhaust pressure (absolute)"),
    "T_supply": (293.15, "K", "supply temperature (T_r), also the temperature of air drawn from exhaust"),
    "T_wall": (293.15, "K", "chamber wall temperature (T_c)"),
    "lambda_wall": (30.0, "W/(m2.K)", "wall heat exchange coefficient (lambda, eq. 24)"),
    "r_gas": (287.0, "J/(kg.K)", "specific gas constant of air"),
    "gamma": (1.4, "1", "ratio of specific heats"),
    "p_P0": (0.0, "Pa", "initial pressure of chamber P; 0 = null-leakage equilibrium of the valve"),
    "p_N0": (0.0, "Pa", "initial pressure of chamber N; 0 = null-leakage equilibrium of the valve"),
    # --- servodistributors (eq. 22 and flow table)
    "omega_valve": (246.0, "rad/s", "servodistributor natural frequency (omega_ns)"),
    "zeta_valve": (0.707, "1", "servodistributor damping ratio (zeta_s)"),
    "u_max": (10.0, "V", "input voltage saturation"),
    "flow_scale": (1.0, "1", "multiplier on the valve flow table (0 = valves shut, for tests)"),
    # --- numerics
    "n_substeps": (10.0, "1", "minimum RK4 sub-steps per millisecond of doStep "
                              "(more are taken automatically when stiff)"),
}

NAMES: tuple[str, ...] = tuple(DEFAULTS)

#: Parameters the FMU declares ``variability="tunable"``: an importer may set them between
#: communication points (scenario events, fault injection). The FMU writes a new value straight into
#: the packed array ``prm`` that the integrator reads, so the physics must read them from ``prm`` at
#: every right-hand-side evaluation and nothing may be derived from them once at initialisation.
#: Every other parameter is ``fixed``: set before initialisation only.
TUNABLE: frozenset[str] = frozenset()
INDEX: dict[str, int] = {name: i for i, name in enumerate(NAMES)}
N_PARAMS = len(NAMES)

# Flat indices used by the jitted code (kept in sync with DEFAULTS by construction).
for _name, _i in INDEX.items():
    globals()["I_" + _name] = _i
del _name, _i


class ParameterError(ValueError):
    """A parameter value that makes no physical sense. ``.name`` is the parameter's name."""

    def __init__(self, name: str, value: float, why: str):
        self.name = name
        self.value = value
        super().__init__(f"invalid parameter {name} = {value!r}: {why}")


def _positive(name: str, v: float) -> None:
    if not v > 0.0:
        raise ParameterError(name, v, "must be > 0")


def _non_negative(name: str, v: float) -> None:
    if not v >= 0.0:
        raise ParameterError(name, v, "must be >= 0")


def validate(values: dict[str, float]) -> None:
    """Raise ParameterError for the first value that makes no physical sense."""
    for name in NAMES:
        v = values[name]
        if not isinstance(v, (int, float)) or math.isnan(v) or math.isinf(v):
            raise ParameterError(name, v, "must be a finite number")
    for name in ("M", "S", "stroke", "D_bore", "V_dead", "p_exhaust", "T_supply", "T_wall",
                 "r_gas", "omega_valve", "zeta_valve", "u_max", "F_static", "v_stribeck",
                 "sigma0", "K_stop"):
        _positive(name, values[name])
    for name in ("K_spring", "b_v", "F_coulomb", "sigma1", "B_stop", "lambda_wall", "d_rod",
                 "flow_scale", "p_P0", "p_N0"):
        _non_negative(name, values[name])
    if not values["p_supply"] > values["p_exhaust"]:
        raise ParameterError("p_supply", values["p_supply"],
                             f"must be > p_exhaust = {values['p_exhaust']!r}")
    if not values["gamma"] > 1.0:
        raise ParameterError("gamma", values["gamma"], "must be > 1")
    if not values["F_coulomb"] <= values["F_static"]:
        raise ParameterError("F_coulomb", values["F_coulomb"],
                             f"must be <= F_static = {values['F_static']!r}")
    if not values["d_rod"] < values["D_bore"]:
        raise ParameterError("d_rod", values["d_rod"], "must be < D_bore")
    if not abs(values["y0"]) <= 0.5 * values["stroke"]:
        raise ParameterError("y0", values["y0"], "must lie within the stroke, |y0| <= stroke/2")
    if not 1.0 <= values["n_substeps"] <= 10000.0:
        raise ParameterError("n_substeps", values["n_substeps"], "must be in [1, 10000]")


def defaults() -> dict[str, float]:
    """A fresh name -> default value dict."""
    return {name: float(v[0]) for name, v in DEFAULTS.items()}


def pack(values: dict[str, float]):
    """Flat float64 array of the parameters, in the order of ``NAMES``."""
    import numpy as np

    return np.array([float(values[name]) for name in NAMES], dtype=np.float64)
