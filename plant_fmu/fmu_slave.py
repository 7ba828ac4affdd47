"""The pythonfmu FMI 2.0 co-simulation class ``ElectroPneumaticPlant``.

This file is the FMU's script. ``plant_fmu.build`` copies it into the FMU's ``resources/`` under a
unique name ``epplant_<hash>.py`` together with the physics modules as the package
``epplant_<hash>_core`` (unique names: two different plant FMUs can live in one process, and the
copy never shadows the installed ``plant_fmu`` package). Imported from the repository as
``plant_fmu.fmu_slave`` it uses ``plant_fmu`` itself.

Per-call cost is kept low: doStep makes one call into the jitted integrator, and getReal on the
outputs only reads values stored at the end of the last step.
"""
from __future__ import annotations

import ctypes
import functools
import importlib
import json
import math
from pathlib import Path

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

_CORE = __package__ if __package__ else __name__ + "_core"
_params = importlib.import_module(_CORE + ".parameters")
_integ = importlib.import_module(_CORE + ".integrator")
_ft = importlib.import_module(_CORE + ".flow_table")
_CORE_DIR = Path(_params.__file__).parent

#: FMI unit definitions: name -> SI base-unit exponents (kg, m, s, K) and an optional factor
_UNITS = {
    "m": dict(m=1), "m/s": dict(m=1, s=-1), "m/s2": dict(m=1, s=-2), "Pa": dict(kg=1, m=-1, s=-2),
    "K": dict(K=1), "N": dict(kg=1, m=1, s=-2), "kg/s": dict(kg=1, s=-1), "V": dict(kg=1, m=2, s=-3, A=-1),
    "kg": dict(kg=1), "N/m": dict(kg=1, s=-2), "N.s/m": dict(kg=1, s=-1), "N.s/m2": dict(kg=1, m=-1, s=-1),
    "m2": dict(m=2), "m3": dict(m=3), "W/(m2.K)": dict(kg=1, s=-3, K=-1),
    "J/(kg.K)": dict(m=2, s=-2, K=-1), "rad/s": dict(s=-1, rad=1), "1": dict(),
}

_OUTPUT_INFO = {
    "y": ("m", "carriage position, 0 at mid-stroke, > 0 grows chamber P"),
    "v": ("m/s", "carriage velocity"),
    "a": ("m/s2", "carriage acceleration"),
    "p_P": ("Pa", "pressure in chamber P (absolute)"),
    "p_N": ("Pa", "pressure in chamber N (absolute)"),
    "T_P": ("K", "gas temperature in chamber P"),
    "T_N": ("K", "gas temperature in chamber N"),
    "F_pneumatic": ("N", "pneumatic force S*(p_P - p_N)"),
    "F_friction": ("N", "total friction force on the carriage (LuGre + viscous), as subtracted "
                        "in eq. 25: > 0 opposes motion towards +y"),
    "qm_P": ("kg/s", "net mass flow into chamber P"),
    "qm_N": ("kg/s", "net mass flow into chamber N"),
    "u_eff_P": ("V", "spool position of servodistributor P, in volts"),
    "u_eff_N": ("V", "spool position of servodistributor N, in volts"),
}


_Py_IncRef = ctypes.pythonapi.Py_IncRef
_Py_IncRef.argtypes = [ctypes.py_object]
_Py_IncRef.restype = None


def _guarded(fn):
    """Wrap an FMI entry point so that a Python exception is logged (naming the cause) and then
    cannot corrupt memory.

    pythonfmu 0.7.0's wrapper releases its references to the instance, the class and the log queue
    when it catches an exception (``handle_py_exception`` -> ``cleanPyObject``) and releases them
    again in ``freeInstance``: a double decref that later crashes the host's garbage collector.
    Each exception therefore takes one extra reference to those three objects first, which turns
    the double release into a small, harmless leak of the failed instance.
    """
    @functools.wraps(fn)
    def wrapper(self, *args):
        try:
            return fn(self, *args)
        except Exception as exc:
            if not getattr(exc, "_plant_logged", False):
                self.log(f"{self.instance_name}: {fn.__name__}: {type(exc).__name__}: {exc}", Fmi2Status.fatal)
            for obj in (self, type(self), self.log_queue):
                _Py_IncRef(obj)
            raise
    return wrapper


class _RealU(Real):
    """pythonfmu Real with a ``unit`` attribute."""

    def __init__(self, name, unit=None, **kwargs):
        super().__init__(name, **kwargs)
        self._unit = unit

    def to_xml(self):
        node = super().to_xml()
        if self._unit is not None:
            node.find("Real").set("unit", self._unit)
        return node


def _initial_outputs() -> list[float]:
    """Output start values written by the build (default parameters), or computed here."""
    f = _CORE_DIR / "initial_outputs.json"
    if f.exists():
        d = json.loads(f.read_text())
        return [float(d[n]) for n in _integ.OUTPUT_NAMES]
    return [float(v) for v in _integ.Plant().out]


class ElectroPneumaticPlant(Fmi2Slave):
    """Complete electropneumatic plant (Girin et al., CDC 2006, section III-B) as an FMU."""

    author = "pneumatic-cosim"
    description = ("Electropneumatic servo plant: two three-way servodistributors (eq. 22 + ISO 6358 "
                   "flow table), chambers P/N with heat exchange (eq. 23-24), carriage with springs, "
                   "LuGre friction and end stops (eq. 25)")
    version = "0.1.0"
    license = "BSD-3-Clause"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # inputs
        self.u_P = 0.0
        self.u_N = 0.0
        self.register_variable(_RealU("u_P", unit="V", causality=Fmi2Causality.input,
                                      variability=Fmi2Variability.continuous,
                                      description="servodistributor P voltage (saturated at +-u_max)"))
        self.register_variable(_RealU("u_N", unit="V", causality=Fmi2Causality.input,
                                      variability=Fmi2Variability.continuous,
                                      description="servodistributor N voltage (saturated at +-u_max)"))
        # outputs: values at the last communication point, read without recomputation
        self._outv = _initial_outputs()
        for i, name in enumerate(_integ.OUTPUT_NAMES):
            unit, desc = _OUTPUT_INFO[name]
            self.register_variable(_RealU(name, unit=unit, causality=Fmi2Causality.output,
                                          variability=Fmi2Variability.continuous,
                                          initial=Fmi2Initial.exact, description=desc,
                                          getter=(lambda i=i: self._outv[i])))
        # parameters
        for name, (value, unit, desc) in _params.DEFAULTS.items():
            setattr(self, name, float(value))
            self.register_variable(_RealU(name, unit=unit, causality=Fmi2Causality.parameter,
                                          variability=Fmi2Variability.fixed, description=desc))
        self._plant = None
        self._t = 0.0

    # ---- guarded pass-throughs of the base class's FMI entry points ---------------------------
    setup_experiment = _guarded(Fmi2Slave.setup_experiment)
    enter_initialization_mode = _guarded(Fmi2Slave.enter_initialization_mode)
    terminate = _guarded(Fmi2Slave.terminate)
    get_real = _guarded(Fmi2Slave.get_real)
    set_real = _guarded(Fmi2Slave.set_real)
    get_integer = _guarded(Fmi2Slave.get_integer)
    set_integer = _guarded(Fmi2Slave.set_integer)
    get_boolean = _guarded(Fmi2Slave.get_boolean)
    set_boolean = _guarded(Fmi2Slave.set_boolean)
    get_string = _guarded(Fmi2Slave.get_string)
    set_string = _guarded(Fmi2Slave.set_string)

    # ---- model description: add unit definitions ------------------------------------------
    def to_xml(self, model_options=dict()):
        from xml.etree.ElementTree import Element, SubElement

        root = super().to_xml(model_options)
        units = Element("UnitDefinitions")
        for name, exps in _UNITS.items():
            u = SubElement(units, "Unit", attrib={"name": name})
            SubElement(u, "BaseUnit", attrib={k: str(v) for k, v in exps.items()})
        children = list(root)
        pos = [i for i, c in enumerate(children) if c.tag == "CoSimulation"][0] + 1
        root.insert(pos, units)
        return root

    # ---- life cycle -------------------------------------------------------------------------
    def _parameter_values(self) -> dict:
        return {name: getattr(self, name) for name in _params.NAMES}

    @_guarded
    def exit_initialization_mode(self):
        values = self._parameter_values()
        try:
            self._plant = _integ.Plant(values)
        except _params.ParameterError as exc:
            self.log(f"{self.instance_name}: {exc}", Fmi2Status.error)
            exc._plant_logged = True
            raise
        self._outv = self._plant.out.tolist()

    @_guarded
    def do_step(self, current_time, step_size):
        pl = self._plant
        u_P = self.u_P
        u_N = self.u_N
        if not (math.isfinite(u_P) and math.isfinite(u_N)):
            self.log(f"{self.instance_name}: non-finite input u_P = {u_P!r}, u_N = {u_N!r} "
                     f"at t = {current_time!r}", Fmi2Status.error)
            return False
        _integ.do_step(pl.x, u_P, u_N, step_size, pl.prm, pl.table.u, pl.table.ratio, pl.table.coef,
                       pl.table.p_ref, pl.table.T_ref, pl.work, pl.out)
        self._outv = pl.out.tolist()
        self._t = current_time + step_size
        return True

    # ---- complete, bit-exact FMU state -------------------------------------------------------
    @_guarded
    def _get_fmu_state(self):
        state = {
            "params": self._parameter_values(),
            "u_P": self.u_P,
            "u_N": self.u_N,
            "t": self._t,
            "outv": list(self._outv),
            "x": None if self._plant is None else self._plant.x.tolist(),
        }
        return state

    @_guarded
    def _set_fmu_state(self, state):
        if "invalid" in state:
            raise ValueError(f"cannot restore FMU state: {state['invalid']}")
        for name, value in state["params"].items():
            setattr(self, name, value)
        self.u_P = state["u_P"]
        self.u_N = state["u_N"]
        self._t = state["t"]
        if state["x"] is None:
            self._plant = None
        else:
            if self._plant is None or self._plant.values != {k: float(v) for k, v in state["params"].items()}:
                self._plant = _integ.Plant(state["params"])
            self._plant.x[:] = np.array(state["x"], dtype=np.float64)
        self._outv = list(state["outv"])
        if self._plant is not None:
            self._plant.out[:] = np.array(self._outv, dtype=np.float64)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        def enc(v):
            if isinstance(v, float):
                return {"f": v.hex()}
            if isinstance(v, dict):
                return {"d": {k: enc(x) for k, x in v.items()}}
            if isinstance(v, list):
                return {"l": [enc(x) for x in v]}
            return {"o": v}
        return json.dumps(enc(state), sort_keys=True).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        """Decode a serialized state; never raises (pythonfmu cannot survive an exception here,
        see _guarded): bad bytes give a marker that _set_fmu_state rejects."""
        try:
            return ElectroPneumaticPlant._decode_state(data)
        except Exception as exc:  # noqa: BLE001
            return {"invalid": f"{type(exc).__name__}: {exc}"}

    @staticmethod
    def _decode_state(data: bytes):
        def dec(v):
            if "f" in v:
                return float.fromhex(v["f"])
            if "d" in v:
                return {k: dec(x) for k, x in v["d"].items()}
            if "l" in v:
                return [dec(x) for x in v["l"]]
            return v["o"]
        return dec(json.loads(data.decode("utf-8")))
