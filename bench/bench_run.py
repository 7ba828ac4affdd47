"""End-to-end speed of `cosim run`, its per-step breakdown, and the ratio to a monolithic loop.

    .venv/bin/python bench/bench_run.py [--scenario scenarios/nominal.yaml] [--repeat 3]

Prints:
1. the wall time of the whole command `cosim run SCENARIO --quiet` (all controllers, start-up,
   results and figures included), first and warm repeats;
2. per controller: the loop's wall time per simulated second, and the mean per-step cost split into
   plant FMI calls (get + set + doStep), controller round trip (of which the controller's own
   compute), recording, and the master's checks;
3. the same plant and controller code stepped in one process with no FMI and no socket
   (plant_fmu.integrator.Plant + controller.factory.build_controller), and the ratio of the
   co-simulation loop to it. This is a benchmark, not a test: it prints figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def end_to_end(scenario: str, repeat: int) -> tuple[list[float], Path]:
    out = Path(tempfile.mkdtemp(prefix="bench-run-"))
    cosim = Path(sys.executable).with_name("cosim")
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([str(cosim), "run", scenario, "--quiet", "--out", str(out)], check=True, cwd=ROOT)
        times.append(time.perf_counter() - t0)
    return times, out


def monolithic(scenario: str, controller: str) -> float:
    """Seconds of wall time per simulated second, plant and controller in one loop, no FMI/socket."""
    from controller.factory import build_controller
    from cosim.controllers import controller_config
    from cosim.scenario import load_scenario
    from plant_fmu.integrator import OUTPUT_NAMES, Plant

    sc = load_scenario(ROOT / scenario)
    spec = next(c for c in sc.controllers if c.name == controller)
    ctl, _ = build_controller(controller_config(sc, spec))
    params = {k: float(v) for k, v in sc.plant.parameters.items()}
    h, N = sc.time.step, int(round((sc.time.stop - sc.time.start) / sc.time.step))
    idx = [OUTPUT_NAMES.index(n) for n in ("y", "v", "a", "p_P", "p_N", "T_P", "T_N")]
    best = np.inf
    for _ in range(3):
        plant = Plant(params)
        meas = np.zeros(7)
        t0 = time.perf_counter()
        for k in range(N + 1):
            meas[:] = plant.out[idx]
            u = ctl.step(k * h, meas)
            if k < N:
                plant.step(u[0], u[1], h)
        best = min(best, time.perf_counter() - t0)
        ctl, _ = build_controller(controller_config(sc, spec))
    return best / (N * h)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="scenarios/nominal.yaml")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    times, out = end_to_end(args.scenario, args.repeat)
    print(f"cosim run {args.scenario} (all controllers, figures included):")
    print("  wall time per command: " + ", ".join(f"{t:.2f} s" for t in times)
          + "  (first run first; target: <= 3 s warm)")
    from cosim.scenario import load_scenario

    sc = load_scenario(ROOT / args.scenario)
    print("per controller (last run):")
    for c in sc.controllers:
        d = out / sc.name / c.name
        man = json.loads((d / "manifest.json").read_text())
        sim = man["stop_time_s"] - man["start_time_s"]
        loop = man["loop_time_s"] / sim
        br = man["step_breakdown_us"]
        import pandas as pd

        compute = float(pd.read_csv(d / "timeseries.csv", usecols=["compute_us"])["compute_us"].mean())
        mono = monolithic(args.scenario, c.name)
        print(f"  {c.name}: loop {loop * 1e3:.0f} ms per simulated second (target <= 200 ms); "
              f"setup {man['setup_time_s']:.2f} s")
        print(f"    per step (mean, us): plant FMI {br['plant_fmi']:.1f} | controller round trip "
              f"{br['controller_round_trip']:.1f} (controller compute {compute:.1f}) | recording "
              f"{br['recording']:.1f} (+ blocks written in the loop {br.get('recording_writes', 0.0):.1f}) | "
              f"checks {br['checks_and_copies']:.1f}")
        print(f"    monolithic loop, same plant and controller code, no FMI, no socket: "
              f"{mono * 1e3:.0f} ms per simulated second; co-simulation / monolithic = {loop / mono:.2f} "
              f"(target <= 2)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
