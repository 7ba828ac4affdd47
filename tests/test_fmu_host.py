"""The `cosim` command exits with its own status after loading the plant FMU, every time.

pythonfmu 0.7.0's wrapper can leave the heap corrupted once the numba-compiled plant has run inside
it; glibc then aborts in the exit-time destructors of C libraries, and a successful run would exit
134. `cosim` exits straight after flushing its output (cosim.cli.entry), so the status a user and CI
see is the command's own. Without that, about half of such processes aborted here.
"""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_cosim_run_exit_status_is_its_own(tmp_path):
    cosim = Path(sys.executable).with_name("cosim")
    for i in range(4):
        out = tmp_path / f"r{i}"
        r = subprocess.run([str(cosim), "run", "scenarios/open_loop_steps.yaml", "--quiet", "--out", str(out),
                            "--set", "time.stop=0.05", "--set", "record.plots=false"],
                           capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert r.returncode == 0, f"run {i}: exit {r.returncode}: {r.stderr[-300:]}"
        manifest = json.loads((out / "open_loop_steps" / "steps" / "manifest.json").read_text())
        assert manifest["complete"] is True


def test_cosim_exit_status_of_an_input_error(tmp_path):
    cosim = Path(sys.executable).with_name("cosim")
    r = subprocess.run([str(cosim), "run", "scenarios/open_loop_steps.yaml", "--set", "time.step=-1"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "time.step" in r.stderr
