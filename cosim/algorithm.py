"""The stepping algorithm: one plant and one controller in lockstep at the communication step h.

At each communication point t_k = t_0 + k·h, k = 0..N (docs/master.md, "Timing of a step"):

1. ``plant.read_outputs()``: the plant outputs at t_k; then the *output observers* (read only:
   range checks, real-time pacing);
2. the measurements [y, v, a, p_P, p_N, T_P, T_N] are taken from the outputs, the *measurement
   manipulators* change them (sensor models, measurement events), and they are sent with t_k;
3. the controller's reply u_k is checked; the *command manipulators* form the input applied on
   [t_k, t_{k+1}) (the controller delay first, then command events); the *plant manipulators* set
   FMU inputs and tunable parameters (plant events); ``plant.write_inputs()``;
4. the *exchange observers* (read only: recording, progress) see the whole exchange;
5. ``plant.do_step(t_k, h)``, except after the last sample.

The interfaces are narrow: an observer or manipulator is an object with ``apply(k, t, ex)`` where
``ex`` is the :class:`Exchange` of preallocated buffers. Observers only read ``ex``; manipulators
write ``ex.meas`` (measurement stage) or ``ex.inputs`` (command stage), or the FMU (plant stage).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .errors import SimulationFault


@dataclass
class Exchange:
    """What is passed between plant and controller at the current communication point."""

    outputs: np.ndarray          # plant outputs at t_k, canonical SI (names: output_names)
    meas: np.ndarray             # sent to the controller: [y, v, a, p_P, p_N, T_P, T_N]
    inputs: np.ndarray           # plant inputs applied on [t_k, t_k+1): [u_P, u_N]
    output_names: list
    controller_names: list
    res: np.ndarray = None       # the controller's outputs at t_k (u_P, u_N first), set each step
    closed_loop: bool = True


@dataclass
class Stages:
    """The observers and manipulators of a run, by the point of the step where they are called."""

    output_observers: list = field(default_factory=list)
    measurement: list = field(default_factory=list)
    command: list = field(default_factory=list)
    plant: list = field(default_factory=list)
    exchange_observers: list = field(default_factory=list)


@dataclass
class Progress:
    """Where the loop is: the last completed step and the mean per-step cost [s] by role."""

    steps_done: int = 0          # communication points fully handled (k + 1 after point k)
    completed: bool = False
    loop_time_s: float = 0.0
    prof: np.ndarray = field(default_factory=lambda: np.zeros(5))
    # prof: plant FMI, controller round trip, exchange observers (recording), checks and copies,
    # pacing waits (excluded from the others)


PROFILE_KEYS = ("plant_fmi", "controller_round_trip", "recording", "checks_and_copies")


def run_steps(plant, ctrl, ex: Exchange, st: Stages, t0: float, h: float, N: int, check_controller,
              take_meas, prog: Progress, pacer=None) -> None:
    """Step k = 0..N as documented above. Raises SimulationFault (or the controller's error) at the
    step where something goes wrong; ``prog`` says how far it got."""
    perf = time.perf_counter
    prof = prog.prof
    out_obs, meas_m, cmd_m, plant_m, ex_obs = (st.output_observers, st.measurement, st.command,
                                               st.plant, st.exchange_observers)
    read, write, step, ctrl_step = plant.read_outputs, plant.write_inputs, plant.do_step, ctrl.step
    meas = ex.meas
    p_plant = p_ctrl = p_obs = p_chk = p_wait = 0.0
    loop0 = perf()
    try:
        for k in range(N + 1):
            t = t0 + k * h
            ta = perf()
            read()
            tb = perf()
            for o in out_obs:
                o.apply(k, t, ex)
            if take_meas is not None:
                take_meas()
            for m in meas_m:
                m.apply(k, t, ex)
            if pacer is not None:
                tw = perf()
                pacer.wait(k)
                tw2 = perf()
                p_wait += tw2 - tw
                tb += tw2 - tw
            tc = perf()
            res = ctrl_step(t, meas)
            td = perf()
            if pacer is not None:
                pacer.sent(k, tc)
            ex.res = res
            check_controller(res, t)
            for m in cmd_m:
                m.apply(k, t, ex)
            for m in plant_m:
                m.apply(k, t, ex)
            te = perf()
            write()
            tf = perf()
            for o in ex_obs:
                o.apply(k, t, ex)
            tg = perf()
            if k < N:
                step(t, h)
            th = perf()
            prog.steps_done = k + 1
            p_plant += (tb - ta) + (tf - te) + (th - tg)
            p_ctrl += td - tc
            p_obs += tg - tf
            p_chk += (tc - tb) + (te - td)
        prog.completed = True
        prog.loop_time_s = perf() - loop0
    finally:
        prof += (p_plant, p_ctrl, p_obs, p_chk, p_wait)


def controller_check(names: list[str], run_name: str):
    """A function (res, t) that raises SimulationFault on NaN or inf in the controller's outputs."""
    from ._kernels import first_not_finite

    first_not_finite(np.zeros(1))  # compiled (or loaded) now, not in the loop

    def check(res, t):
        i = first_not_finite(res)
        if i >= 0:
            raise SimulationFault(f"controller {run_name}: output {names[i]} is {res[i]} at t={t:.6g} s",
                                  component=run_name, time=t)
    return check
