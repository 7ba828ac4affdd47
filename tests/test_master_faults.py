"""Every class of fault stops the run with a one-line message and keeps a readable partial result."""

import json

import numpy as np
import pytest

from _fixtures import probe_fmu  # noqa: F401
from cosim.errors import SimulationFault
from cosim.master import run_one
from cosim.recording import CHUNK, read_timeseries
from cosim.scenario import parse_scenario


class Const:
    output_names = ("u_P", "u_N")
    pid = 0

    def __init__(self, u=0.1, bad_at=None):
        self.u, self.bad_at = u, bad_at

    def step(self, t, meas):
        if self.bad_at is not None and t >= self.bad_at - 1e-12:
            return np.array([np.nan, 0.0])
        return np.array([self.u, -self.u])

    def close(self):
        pass


def _sc(fmu, **params):
    return parse_scenario({
        "name": "faults", "plant": {"fmu": str(fmu), "parameters": params},
        "time": {"stop": 2.0, "step": 0.001},
        "controllers": [{"name": "c", "cf": {}}],
        "record": {"mat": False, "plots": False},
    }, "test")


def _check_partial(out, t_fault):
    folder = out / "faults" / "c"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["complete"] is False
    assert manifest["error"]
    d = read_timeseries(folder / "timeseries.csv")
    # everything recorded before the fault is there (nothing lost beyond the fault itself)
    assert d["time"][-1] == pytest.approx(t_fault, abs=1.5e-3)
    assert len(d["time"]) > CHUNK
    return manifest


def test_fmu_error_names_call_time_and_log(probe_fmu, tmp_path):
    with pytest.raises(SimulationFault) as e:
        run_one(_sc(probe_fmu, fail_at=0.7), "c", lambda: Const(), tmp_path, progress=False)
    msg = str(e.value)
    assert "\n" not in msg
    assert "fmi2DoStep" in msg and "t=0.7 s" in msg and "failing on purpose" in msg
    _check_partial(tmp_path, 0.7)


def test_nan_in_plant_output(probe_fmu, tmp_path):
    with pytest.raises(SimulationFault, match=r"plant: output y is nan at t=0\.80\d* s"):
        run_one(_sc(probe_fmu, nan_at=0.8), "c", lambda: Const(), tmp_path, progress=False)
    _check_partial(tmp_path, 0.8)


def test_pressure_below_zero(probe_fmu, tmp_path):
    with pytest.raises(SimulationFault, match=r"output p_P = -1 is outside its physical range"):
        run_one(_sc(probe_fmu, negp_at=0.9), "c", lambda: Const(), tmp_path, progress=False)
    _check_partial(tmp_path, 0.9)


def test_nan_from_controller(probe_fmu, tmp_path):
    with pytest.raises(SimulationFault, match=r"controller c: output u_P is nan at t=0\.6"):
        run_one(_sc(probe_fmu), "c", lambda: Const(bad_at=0.6), tmp_path, progress=False)
    _check_partial(tmp_path, 0.6)


def test_unknown_parameter_is_an_input_error_and_writes_nothing(probe_fmu, tmp_path):
    from cosim.errors import CosimError

    with pytest.raises(CosimError, match=r"plant.parameters: 'nope' is not a variable of the FMU"):
        run_one(_sc(probe_fmu, nope=1.0), "c", lambda: Const(), tmp_path, progress=False)
    assert not (tmp_path / "faults").exists()
