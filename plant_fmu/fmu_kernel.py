"""The Python side of the plant FMU: what its C wrapper (``plant_fmu/fmi2/``) calls.

The wrapper answers every FMI call in C. ``fmi2GetReal``/``fmi2SetReal`` read and write C arrays,
and ``fmi2DoStep`` calls :data:`step_kernel`, a C-callable numba function, directly: a step never
enters the Python interpreter. Python is used only to build a plant from its parameters
(validation, the initial state, the flow table) in ``fmi2ExitInitializationMode``, and to validate a
tunable parameter set between steps.

    step_kernel(x, u_P, u_N, h, prm, ug, nu, rg, nr, coef, p_ref, T_ref, work, out) -> n_substeps

is ``integrator.do_step`` on raw pointers: the arrays are viewed in place with the shapes that
:func:`new_plant` reports, so the compiled step is the same code the Python API runs, and its
results are bit-identical.
"""
from __future__ import annotations

from numba import carray, cfunc, types

from . import parameters as P
from ._jit import CACHE
from .integrator import N_OUT, N_PRM, N_STATES, Plant, do_step

_f8p = types.CPointer(types.float64)
SIGNATURE = types.int32(_f8p, types.float64, types.float64, types.float64, _f8p, _f8p, types.int64,
                        _f8p, types.int64, _f8p, types.float64, types.float64, _f8p, _f8p)


@cfunc(SIGNATURE, cache=CACHE)
def step_kernel(x, u_P, u_N, h, prm, ug, nu, rg, nr, coef, p_ref, T_ref, work, out):
    """Advance the state x [N_STATES] over h [s] with u_P, u_N [V] held; outputs at t+h to out."""
    return do_step(carray(x, N_STATES), u_P, u_N, h, carray(prm, N_PRM), carray(ug, nu),
                   carray(rg, nr), carray(coef, (2, 4, nu, nr)), p_ref, T_ref,
                   carray(work, (6, N_STATES)), carray(out, N_OUT))


#: what the C wrapper was generated for; checked when it loads this module
LAYOUT = (N_STATES, P.N_PARAMS, N_PRM, N_OUT)


def kernel_address() -> int:
    """Address of the compiled :data:`step_kernel` (a C function pointer)."""
    return int(step_kernel.address)


def new_plant(values) -> tuple:
    """A plant for parameter ``values`` (floats in the order of ``parameters.NAMES``).

    Returns (plant, x, prm, ug, nu, rg, nr, coef, p_ref, T_ref, work, out): the plant object (the C
    side holds a reference while the instance lives) and the addresses of its float64 arrays, their
    sizes and the table's reference state. Raises ParameterError naming a nonsensical parameter."""
    plant = Plant(dict(zip(P.NAMES, (float(v) for v in values))))
    t = plant.table
    for a in (plant.x, plant.prm, t.u, t.ratio, t.coef, plant.work, plant.out):
        assert a.flags.c_contiguous and a.dtype.kind == "f" and a.itemsize == 8
    return (plant, plant.x.ctypes.data, plant.prm.ctypes.data, t.u.ctypes.data, len(t.u),
            t.ratio.ctypes.data, len(t.ratio), t.coef.ctypes.data, float(t.p_ref), float(t.T_ref),
            plant.work.ctypes.data, plant.out.ctypes.data)


def validate(values) -> None:
    """Raise ParameterError if parameter ``values`` (in the order of NAMES) make no physical sense."""
    P.validate(dict(zip(P.NAMES, (float(v) for v in values))))
