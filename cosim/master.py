"""The co-simulation master: a system of one plant FMU and one controller, stepped in lockstep.

Timing (sampled data, zero-order hold), at each communication point t_k = t_0 + k·h, k = 0..N:

1. read the plant outputs at t_k (after doStep to t_k, or after initialisation for k = 0);
2. send the measurements [y, v, a, p_P, p_N, T_P, T_N] and t_k to the controller;
3. receive its command u_k; with ``controller_delay_steps = d`` the input applied on [t_k, t_k+1)
   is u_{k-d} (0 V, the valve's null position, for k < d); set it on the plant;
4. record the sample (t_k, outputs at t_k, input applied on [t_k, t_k+1), controller signals at t_k);
5. doStep(t_k, h), except after the last sample k = N (t_N = stop time).

The controller's computing time counts as zero simulated time. docs/master.md says the same, and
tests/test_master_semantics.py checks it on a test FMU whose answer is known by hand.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import CosimError, SimulationFault
from .recording import TimeseriesWriter, read_timeseries, sanitize, utc_now, versions, write_json_atomic
from .units import parse_unit

MEASUREMENTS = ["y", "v", "a", "p_P", "p_N", "T_P", "T_N"]

# Physical range of each canonical output; a value outside (lo, hi), NaN or inf stops the run.
PHYSICAL_RANGE = {
    "y": (-1.0, 1.0), "v": (-100.0, 100.0), "a": (-1e7, 1e7),
    "p_P": (0.0, 1e8), "p_N": (0.0, 1e8), "T_P": (0.0, 5000.0), "T_N": (0.0, 5000.0),
}


@dataclass
class RunResult:
    scenario: str
    name: str
    directory: Path
    metrics: dict
    complete: bool
    error: str | None = None
    criteria: list = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.complete and all(c["passed"] or c.get("known_deviation") for c in self.criteria)

    def dataframe(self):
        """The recorded time series as a pandas DataFrame."""
        import pandas as pd

        return pd.read_csv(self.directory / "timeseries.csv")


class OpenLoopSource:
    """A 'controller' that plays signals into u_P and u_N, in the master's own process."""

    def __init__(self, name, f_P, f_N):
        self.name = name
        self.f_P, self.f_N = f_P, f_N
        self.output_names = ("u_P", "u_N")
        self.pid = os.getpid()
        self._out = np.zeros(2)

    def step(self, t, meas):
        self._out[0] = self.f_P(t)
        self._out[1] = self.f_N(t)
        return self._out

    def close(self):
        pass


# -- plant -----------------------------------------------------------------------------------------

def plant_fmu_path(sc) -> Path:
    if sc.plant.fmu == "builtin":
        from plant_fmu.build import default_fmu_path, ensure_fmu

        return Path(ensure_fmu(default_fmu_path()))
    p = Path(sc.plant.fmu)
    if not p.is_absolute():
        p = Path(getattr(sc, "_base_dir", Path("."))) / p
    if not p.is_file():
        raise CosimError(f"{getattr(sc, '_source', 'scenario')}: plant.fmu: file not found: {p}")
    return p


def open_plant(sc, needs: list[str]):
    """Load the plant FMU and check its mapping offers what the run needs (all problems at once)."""
    from .binding import PlantBinding

    return PlantBinding(sc, plant_fmu_path(sc), needs, extra=sc.record.extra_outputs)


# -- the run ---------------------------------------------------------------------------------------

def metric_settings(sc, traj) -> tuple[float, float, list[tuple[float, float]]]:
    """(band m, convergence window end s, steady-state windows) for a scenario."""
    m = sc.metrics
    t0 = sc.time.start
    y_d0 = traj.eval(t0)[0]
    y0 = plant_y0(sc)
    s0 = abs(y0 - y_d0)
    band = m.convergence_band_m if m.convergence_band_m is not None else m.convergence_band_percent / 100 * max(s0, 1e-9)
    t_end = m.convergence_window_end
    if t_end is None:
        moves = traj.moves()
        t_end = moves[0].t0 if moves and moves[0].t0 > t0 else sc.time.stop
    windows = [tuple(w) for w in m.steady_state_windows] or [(max(t0, t_end - 0.05), t_end)]
    return band, t_end, windows


def plant_y0(sc) -> float:
    """The carriage's initial position y0 [m] that the scenario sets on the plant (default 0)."""
    v = sc.plant.parameters.get("y0", 0.0)
    return float(v) if isinstance(v, (int, float)) else float(parse_unit(v.unit).to_si(v.value))


def run_one(sc, run_name: str, make_controller, out_root: Path, *, progress: bool = True) -> RunResult:
    """Run the scenario ``sc`` with one controller; write results under out_root/<scenario>/<run>."""
    from controller.trajectory import trajectory_from_spec

    traj = trajectory_from_spec(sc.reference)
    closed_loop = run_name != (sc.open_loop.name if sc.open_loop else None)
    plant = open_plant(sc, MEASUREMENTS if closed_loop else [])
    slave = plant.slave
    out_names = plant.output_names
    out_dir = Path(out_root) / sc.name / run_name
    t0, t_stop, h = sc.time.start, sc.time.stop, sc.time.step
    N = int(round((t_stop - t0) / h))
    delay = sc.controller_delay_steps
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        plant.close()
        raise CosimError(f"--out: cannot create the results folder {out_dir}: {e.strerror}") from None
    ctrl = None
    writer = None
    wall0 = time.perf_counter()
    manifest = {
        "scenario": sc.name, "run": run_name, "scenario_file": getattr(sc, "_source", None),
        "scenario_sha256": getattr(sc, "_sha256", None), "seed": sc.seed,
        "fmu": {"path": str(slave.path), "sha256": slave.sha256, "guid": slave.guid,
                "fmi_version": slave.fmi_version, "model_name": slave.md.modelName,
                "kind": getattr(slave, "kind", "CoSimulation"), "isolation": sc.plant.isolation,
                "worker_pid": getattr(slave, "pid", None),
                "capabilities": getattr(plant, "capabilities", None), "notes": list(getattr(plant, "notes", []))},
        "step_size_s": h, "start_time_s": t0, "stop_time_s": t_stop,
        "controller_delay_steps": delay, "master_pid": os.getpid(), "controller_pid": None,
        "started_utc": utc_now(), "versions": versions(), "complete": False, "error": None,
    }
    steps_done = 0
    prof = np.zeros(4)  # seconds in: plant (get+set+doStep), controller round trip, recording, checks
    error = None
    interrupted = False
    try:
        np.random.seed(sc.seed)
        plant.start(t0, t_stop, h)
        outputs = plant.outputs
        inputs = plant.inputs
        ctrl = make_controller()
        manifest["controller_pid"] = ctrl.pid
        meas_idx = np.array([out_names.index(n) for n in MEASUREMENTS]) if closed_loop else None
        meas = np.zeros(len(MEASUREMENTS))
        lo = np.array([PHYSICAL_RANGE.get(n, (-math.inf, math.inf))[0] for n in out_names])
        hi = np.array([PHYSICAL_RANGE.get(n, (-math.inf, math.inf))[1] for n in out_names])
        extra = [n for n in ctrl.output_names if n not in ("u_P", "u_N")]
        extra_idx = [i for i, n in enumerate(ctrl.output_names) if n not in ("u_P", "u_N")]
        ctrl_names = list(ctrl.output_names)
        columns = ["time", "y_d", "e"] + out_names + ["u_P", "u_N"] + \
            [n if n not in out_names + ["y_d", "e"] else f"ctrl_{n}" for n in extra]
        for stale in ("timeseries.csv", "metrics.json", "timeseries.mat"):
            (out_dir / stale).unlink(missing_ok=True)
        writer = TimeseriesWriter(out_dir / "timeseries.csv", columns)
        write_json_atomic(out_dir / "manifest.json", sanitize(manifest))
        n_out = len(out_names)
        iy = out_names.index("y") if "y" in out_names else None
        iyd = ctrl_names.index("y_d") if "y_d" in ctrl_names else None  # the controller's own y_d(t_k)
        above = np.zeros(len(out_names), dtype=bool)
        below = np.zeros(len(out_names), dtype=bool)
        history = np.zeros((delay + 1, 2))  # ring of commanded inputs for the delay
        bar = _progress(N, sc.name, run_name) if progress else None
        perf = time.perf_counter
        every = sc.record.every
        loop0 = perf()
        manifest["setup_time_s"] = loop0 - wall0
        for k in range(N + 1):
            t = t0 + k * h
            ta = perf()
            plant.read_outputs()
            tb = perf()
            np.greater(outputs, lo, out=above)  # NaN compares false: caught here too
            np.less(outputs, hi, out=below)
            np.logical_and(above, below, out=above)
            if not above.all():
                raise _range_fault(out_names, outputs, lo, hi, t)
            if closed_loop:
                np.take(outputs, meas_idx, out=meas)
            tc = perf()
            res = ctrl.step(t, meas)
            td = perf()
            if not math.isfinite(float(np.add.reduce(res))):  # a NaN or inf anywhere makes the sum so
                bad = ctrl_names[int(np.nonzero(~np.isfinite(res))[0][0])]
                raise SimulationFault(f"controller {run_name}: output {bad} is {res[ctrl_names.index(bad)]} "
                                      f"at t={t:.6g} s", component=run_name, time=t)
            slot = k % (delay + 1)
            history[slot, 0] = res[0]
            history[slot, 1] = res[1]
            if k >= delay:
                applied = history[(k - delay) % (delay + 1)]
                inputs[0] = applied[0]
                inputs[1] = applied[1]
            else:
                inputs[0] = inputs[1] = 0.0
            te = perf()
            plant.write_inputs()
            tf = perf()
            if k % every == 0 or k == N:
                row = writer.next_row()
                y_d = res[iyd] if iyd is not None else traj.eval(t)[0]
                row[0] = t
                row[1] = y_d
                row[2] = (outputs[iy] - y_d) if iy is not None else math.nan
                row[3:3 + n_out] = outputs
                row[3 + n_out] = inputs[0]
                row[4 + n_out] = inputs[1]
                if extra_idx:
                    row[5 + n_out:] = res[extra_idx]
            tg = perf()
            if k < N:
                plant.do_step(t, h)
            th = perf()
            steps_done = k
            prof[0] += (tb - ta) + (tf - te) + (th - tg)
            prof[1] += td - tc
            prof[2] += tg - tf
            prof[3] += (tc - tb) + (te - td)
            if bar is not None and k % 50 == 0:
                bar.update(50 if k else 0)
        if bar is not None:
            bar.close()
        loop_wall = perf() - loop0
        manifest["complete"] = True
    except SimulationFault as e:
        error = e
    except KeyboardInterrupt:
        interrupted = True
        error = SimulationFault(f"interrupted by the user at t={t0 + steps_done * h:.6g} s", "master",
                                t0 + steps_done * h)
    except CosimError as e:
        error = SimulationFault(str(e), "controller" if ctrl is None else run_name)
    finally:
        if ctrl is not None:
            try:
                ctrl.close()
            except Exception:
                pass
        plant.close()
        if writer is not None:
            writer.close()
    wall = time.perf_counter() - wall0
    manifest["wall_time_s"] = wall
    if manifest["complete"]:
        manifest["loop_time_s"] = loop_wall
    manifest["steps"] = steps_done + 1 if manifest["complete"] else steps_done
    if manifest["steps"]:
        per = prof / max(1, manifest["steps"]) * 1e6
        manifest["step_breakdown_us"] = {"plant_fmi": per[0], "controller_round_trip": per[1],
                                         "recording": per[2], "checks_and_copies": per[3]}
    manifest["finished_utc"] = utc_now()
    if error is not None:
        manifest["error"] = str(error)
    metrics, crits = {}, []
    if writer is None:
        if error is not None:
            raise error
    else:
        write_json_atomic(out_dir / "manifest.json", sanitize(manifest))
        data = read_timeseries(out_dir / "timeseries.csv") if writer.rows_written else None
        if data is not None and len(data["time"]) > 1 and closed_loop:
            band, t_end, windows = metric_settings(sc, traj)
            from .metrics import check_criteria, compute_metrics

            metrics = compute_metrics(data, band=band, t_conv_end=t_end, windows=windows,
                                      wall_time_s=manifest.get("loop_time_s", wall))
            spec = next((c for c in sc.controllers if c.name == run_name), None)
            if spec is not None and manifest["complete"]:
                known = {k.partition(".")[2]: v for k, v in sc.known_deviations.items()
                         if k.partition(".")[0] == run_name}
                crits = check_criteria(metrics, spec.criteria, known)
            write_json_atomic(out_dir / "metrics.json", sanitize(
                {"scenario": sc.name, "controller": run_name, "complete": manifest["complete"],
                 "metrics": metrics, "criteria": crits,
                 "settings": {"convergence_band_m": band, "convergence_window_end_s": t_end,
                              "steady_state_windows_s": windows}}))
        if data is not None and sc.record.mat:
            _write_mat(out_dir / "timeseries.mat", data)
        if data is not None and sc.record.plots and len(data["time"]) > 1:
            from .plots import run_figures

            run_figures(data, out_dir, title=f"{sc.name} / {run_name}")
    if interrupted:
        raise KeyboardInterrupt
    result = RunResult(sc.name, run_name, out_dir, metrics, bool(manifest["complete"]),
                       str(error) if error else None, crits)
    if error is not None:
        error.result = result  # type: ignore[attr-defined]
        raise error
    return result


def _range_fault(names, values, lo, hi, t) -> SimulationFault:
    for n, v, a, b in zip(names, values, lo, hi):
        if not math.isfinite(v):
            return SimulationFault(f"plant: output {n} is {v} at t={t:.6g} s", "plant", t)
        if not (a < v < b):
            return SimulationFault(f"plant: output {n} = {v:.6g} is outside its physical range "
                                   f"({a:g}, {b:g}) at t={t:.6g} s", "plant", t)
    return SimulationFault(f"plant: an output is out of range at t={t:.6g} s", "plant", t)


def _write_mat(path: Path, data: dict) -> None:
    from scipy.io import savemat

    savemat(path, {k: v for k, v in data.items()}, do_compression=True)


def _progress(total: int, scenario: str, run: str):
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc=f"{scenario}/{run}", unit="step", delay=1.0, leave=False,
                file=sys.stderr, mininterval=0.25)
