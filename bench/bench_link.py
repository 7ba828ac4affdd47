"""Round trip of one controller step over the link (master -> controller process -> master).

    .venv/bin/python bench/bench_link.py [--steps 20000] [--controller ism|cf] [--json]

For each variant (transport x busy-poll) prints the median and p99 of the wall round trip of
ControllerLink.step, and the server-side controller compute time carried in the reply
("compute_us"). Between steps the master idles for --gap-us (default 30 µs), standing in for the
plant's doStep and the recording.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from controller.link import ControllerLink  # noqa: E402
from controller.synthetic import example_model_dict  # noqa: E402


def spin_wait_ns(ns):
    end = time.perf_counter_ns() + ns
    while time.perf_counter_ns() < end:
        pass                                        # stands in for doStep: busy, no yield


def run(cfg, transport, spin_us, steps, gap_us):
    with ControllerLink.start(cfg, transport=transport, spin_us=spin_us, server_spin_us=spin_us) as link:
        meas = np.array([0.0, 0.0, 0.0, 5.3e5, 5.3e5, 293.15, 293.15])
        out = np.empty(len(link.output_names))
        i_c = link.output_names.index("compute_us")
        rt = np.empty(steps)
        comp = np.empty(steps)
        h = cfg["h"]
        for k in range(200):                       # warm-up
            link.step(k * h, meas, out=out)
        perf = time.perf_counter_ns
        for k in range(steps):
            meas[0] = 1e-4 * np.sin(k * 1e-2)
            t0 = perf()
            link.step((200 + k) * h, meas, out=out)
            rt[k] = perf() - t0
            comp[k] = out[i_c]
            if gap_us:
                spin_wait_ns(int(gap_us * 1000))
    rt /= 1e3
    return {"transport": transport, "spin_us": spin_us,
            "round_trip_median_us": float(np.median(rt)), "round_trip_p99_us": float(np.percentile(rt, 99)),
            "compute_median_us": float(np.median(comp)), "compute_p99_us": float(np.percentile(comp, 99))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--controller", choices=("ism", "cf"), default="ism")
    ap.add_argument("--gap-us", type=float, default=30.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    cfg = {"controller": args.controller, "name": args.controller.upper(), "h": 1e-3, "reference": "paper",
           "model": example_model_dict(), "settings": {}}
    variants = [("unix", 200.0), ("unix", 0.0), ("tcp", 200.0), ("tcp", 0.0)]
    results = [run(cfg, tr, sp, args.steps, args.gap_us) for tr, sp in variants]
    if args.json:
        print(json.dumps({"controller": args.controller, "steps": args.steps, "cpus": os.cpu_count(),
                          "results": results}, indent=2))
        return
    print(f"controller={args.controller} steps={args.steps} gap={args.gap_us} µs cpus={os.cpu_count()}")
    print(f"{'transport':<10}{'busy-poll µs':>13}{'RT median µs':>14}{'RT p99 µs':>11}"
          f"{'compute med µs':>16}{'compute p99 µs':>16}")
    for r in results:
        print(f"{r['transport']:<10}{r['spin_us']:>13.0f}{r['round_trip_median_us']:>14.1f}"
              f"{r['round_trip_p99_us']:>11.1f}{r['compute_median_us']:>16.1f}{r['compute_p99_us']:>16.1f}")


if __name__ == "__main__":
    main()
