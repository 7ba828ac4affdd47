"""Sweep throughput and per-run overhead.

    .venv/bin/python bench/bench_sweep.py [--points 4] [--stop 1.0] [--repeat 1] [--dask]

1. Throughput: a sweep of ``--points`` masses x {ISM, CF} runs of ``--stop`` s on the nominal base,
   with 1 and 2 local workers (fresh results folder each time, so nothing is reused), and the
   parallel efficiency T1 / (2 T2). ``--dask`` also times 2 workers of a Dask LocalCluster.
2. Per-run overhead beyond the simulation loop, from the runs themselves (task time minus the time
   of the stepping loop, from each manifest's step breakdown) and component by component in a warm
   process: worker process start, FMU extraction (cache hit), FMU instantiate + initialise + free,
   controller process start + stop.

Numbers depend on the load of the machine; on a 2-core VM shared with other jobs, repeat.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _noop():
    return 0


def sweep_file(d: Path, points: int) -> Path:
    ms = [round(0.8 + i * (1.0 / max(1, points - 1)), 6) for i in range(points)]
    p = d / "bench.yaml"
    p.write_text(f"name: bench\nbase: {ROOT / 'scenarios' / 'nominal.yaml'}\n"
                 f"parameters:\n  plant.parameters.M: {{values: {json.dumps(ms)}}}\n")
    return p


def loop_time(run_dir: Path) -> float:
    m = json.loads((run_dir / "manifest.json").read_text())
    return m["steps"] * sum(m["step_breakdown_us"].values()) * 1e-6


def throughput(path: Path, stop: float, workers: int, out: Path, scheduler=None, spin_us=None):
    from cosim.sweep import load_sweep, run_sweep

    sw = load_sweep(path, [f"time.stop={stop}"])
    t0 = time.perf_counter()
    res = run_sweep(sw, out=out, workers=workers, scheduler=scheduler, progress=False, resume=False,
                    report=False, spin_us=spin_us)
    wall = time.perf_counter() - t0
    rows = []
    for t in sw.tasks:
        r = json.loads((res.directory / "runs" / t.key / "result.json").read_text())
        lt = loop_time(res.directory / "runs" / t.key / t.controller)
        rows.append((t.controller, r["task_time_s"], lt))
    return wall, len(sw.tasks), res.n_failed, rows


def components(stop: float) -> dict:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from cosim.controllers import start_controller
    from cosim.fmu import extract_fmu
    from cosim.master import MEASUREMENTS, open_plant, plant_fmu_path
    from cosim.scenario import load_scenario
    from cosim.sweep import _warm_worker

    out = {}
    t = []
    for _ in range(3):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(1, mp_context=mp.get_context("forkserver"), initializer=_warm_worker) as ex:
            ex.submit(_noop).result()
        t.append(time.perf_counter() - t0)
    out["worker process start (once per worker)"] = statistics.median(t)
    sc = load_scenario(ROOT / "scenarios" / "nominal.yaml", [f"time.stop={stop}"])
    fmu = plant_fmu_path(sc)
    p = open_plant(sc, MEASUREMENTS)  # warm: first instance loads numba code
    p.start(0.0, stop, 1e-3)
    p.close()
    t = []
    for _ in range(5):
        t0 = time.perf_counter()
        extract_fmu(fmu)
        t.append(time.perf_counter() - t0)
    out["FMU extraction (sha256 + cache hit)"] = statistics.median(t)
    t = []
    for _ in range(5):
        t0 = time.perf_counter()
        p = open_plant(sc, MEASUREMENTS)
        p.start(0.0, stop, 1e-3)
        p.close()
        t.append(time.perf_counter() - t0)
    out["FMU load + instantiate + initialise + free"] = statistics.median(t)
    for spec in sc.controllers:
        start_controller(sc, spec).close()
        t = []
        for _ in range(3):
            t0 = time.perf_counter()
            start_controller(sc, spec).close()
            t.append(time.perf_counter() - t0)
        out[f"controller process start + stop ({spec.name}), cosim run"] = statistics.median(t)
    from cosim.sweep import ControllerServer

    server = ControllerServer(0.0)
    try:
        for spec in sc.controllers:
            server.connect(sc, spec).close()
            t = []
            for _ in range(3):
                t0 = time.perf_counter()
                server.connect(sc, spec).close()
                t.append(time.perf_counter() - t0)
            out[f"controller connect + configure + stop ({spec.name}), sweep"] = statistics.median(t)
    finally:
        server.stop()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=4, help="masses (runs = 2 x points)")
    ap.add_argument("--stop", type=float, default=1.0, help="simulated time of each run, s")
    ap.add_argument("--repeat", type=int, default=1, help="repeat the throughput measurement")
    ap.add_argument("--dask", action="store_true", help="also time a Dask LocalCluster of 2 workers")
    ap.add_argument("--spin-us", type=float, default=None,
                    help="controller link busy-poll time (default: the sweep's automatic choice)")
    args = ap.parse_args(argv)
    import os

    print(f"{os.cpu_count()} CPUs; load average before: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        d = Path(tmp)
        path = sweep_file(d, args.points)
        configs = [("local", 1, None), ("local", 2, None)] + ([("dask", 2, "local")] if args.dask else [])
        walls: dict = {}
        all_rows = []
        for rep in range(args.repeat):
            for kind, w, sched in configs:
                wall, n, failed, rows = throughput(path, args.stop, w, d / f"{kind}{w}-{rep}", sched,
                                                   args.spin_us)
                walls.setdefault((kind, w), []).append(wall)
                all_rows += rows
                print(f"{kind:5s} {w} worker(s): {n} runs of {args.stop:g} s in {wall:6.2f} s = "
                      f"{n / wall:5.2f} runs/s ({failed} failed)", flush=True)
        if args.spin_us is None:  # 1 worker with the link settings of 2 workers (blocking, no spin)
            for rep in range(args.repeat):
                wall, n, failed, _ = throughput(path, args.stop, 1, d / f"local1-block-{rep}", None, 0.0)
                walls.setdefault(("local-block", 1), []).append(wall)
                print(f"local 1 worker(s), link blocking: {n} runs in {wall:6.2f} s = {n / wall:5.2f} runs/s",
                      flush=True)
        t1 = min(walls[("local", 1)])
        t2 = min(walls[("local", 2)])
        print(f"parallel efficiency on 2 workers (best of {args.repeat}): T1 / (2 T2) = "
              f"{t1:.2f} / (2 x {t2:.2f}) = {100 * t1 / (2 * t2):.0f} %")
        if ("local-block", 1) in walls:
            tb = min(walls[("local-block", 1)])
            print(f"  at equal link settings (1 worker also blocking): {tb:.2f} / (2 x {t2:.2f}) = "
                  f"{100 * tb / (2 * t2):.0f} %")
        if args.dask:
            td = min(walls[("dask", 2)])
            print(f"dask LocalCluster, 2 workers: {td:.2f} s ({100 * t1 / (2 * td):.0f} % efficiency)")
        print("\nper-run time in the workers (median over runs; the first run of each worker also loads "
              "numba's compiled plant code):")
        for ctrl in sorted({r[0] for r in all_rows}):
            rs = [r for r in all_rows if r[0] == ctrl]
            task = statistics.median(r[1] for r in rs)
            loop = statistics.median(r[2] for r in rs)
            over = statistics.median(r[1] - r[2] for r in rs)
            print(f"  {ctrl:4s} task {task:6.3f} s  stepping loop {loop:6.3f} s  overhead {over:6.3f} s "
                  f"= {100 * over / task:4.1f} % of the run, {100 * over / args.stop:4.1f} % of {args.stop:g} s "
                  f"simulated")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print("\noverhead components (warm process, median):")
    for k, v in components(args.stop).items():
        print(f"  {k:48s} {1e3 * v:8.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
