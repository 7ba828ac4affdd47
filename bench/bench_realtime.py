"""Real-time pacing: lateness of the send to the controller at h = 1 ms, RTF 1.0, 10 s simulated.

    .venv/bin/python bench/bench_realtime.py [--stop 10] [--rtf 1.0] [--controller CF]

Runs `cosim run scenarios/nominal.yaml --realtime` (one controller, figures off) and prints p50,
p99 and max lateness, the deadline misses and the achieved real-time factor from manifest.json.
Targets (issue 14): p99 <= 200 us, max <= 2 ms, misses <= 0.1 % of the steps, RTF within 0.1 %.
``--timer`` also measures the machine itself, with no simulation: a bare Python loop that waits for
10,000 absolute deadlines 1 ms apart, once sleeping until 200 µs before each deadline and then
spinning, once spinning the whole millisecond. It shows how late the operating system's sleep
wakes up, which is why a paced step spins by default (``realtime.spin_s``, docs/master.md).
A benchmark, not a test: it prints figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def timer_lateness(spin_s: float, n: int = 10_000, period: float = 1e-3) -> np.ndarray:
    """Lateness [s] of a bare loop's wake-ups at n absolute deadlines: sleep to spin_s before, spin."""
    perf = time.perf_counter
    late = np.empty(n)
    start = perf() + 0.01
    for k in range(n):
        deadline = start + k * period
        rest = deadline - spin_s - perf()
        if rest > 0:
            time.sleep(rest)
        now = perf()
        while now < deadline:
            now = perf()
        late[k] = now - deadline
    return late


def steal_s() -> float | None:
    """CPU time the hypervisor gave to others while this VM's CPUs wanted to run (/proc/stat), s."""
    try:
        with open("/proc/stat") as fh:
            fields = fh.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _stolen(s0) -> str:
    s1 = steal_s()
    return "" if s0 is None or s1 is None else f"; CPU time stolen by the hypervisor meanwhile: {1e3 * (s1 - s0):.0f} ms"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=10.0)
    ap.add_argument("--rtf", type=float, default=1.0)
    ap.add_argument("--controller", default="CF")
    ap.add_argument("--spin-s", type=float, default=None, help="realtime.spin_s (default: the scenario's)")
    ap.add_argument("--timer", action="store_true", help="also time the bare sleep and spin of this machine")
    args = ap.parse_args()
    if args.timer:
        for label, spin in (("sleep, then spin the last 200 us", 2e-4), ("spin the whole 1 ms", 1e-3)):
            s0 = steal_s()
            us = timer_lateness(spin) * 1e6
            print(f"bare loop, 10000 deadlines 1 ms apart, {label}: lateness p50 {np.median(us):.1f} us | "
                  f"p99 {np.percentile(us, 99):.1f} us | max {us.max():.0f} us | > 500 us: {(us > 500).sum()}"
                  + _stolen(s0))
    out = Path(tempfile.mkdtemp(prefix="bench-rt-"))
    cosim = Path(sys.executable).with_name("cosim")
    s0 = steal_s()
    subprocess.run([str(cosim), "run", "scenarios/nominal.yaml", "--realtime", "--rtf", str(args.rtf),
                    "--controller", args.controller, "--quiet", "--out", str(out),
                    "--set", f"time.stop={args.stop}", "--set", "record.plots=false",
                    "--set", "record.mat=false",
                    *(["--set", f"realtime.spin_s={args.spin_s}"] if args.spin_s is not None else [])],
                   check=True, cwd=ROOT)
    stolen = _stolen(s0)
    man = json.loads((out / "nominal" / args.controller / "manifest.json").read_text())
    rt = man["realtime"]
    n = rt["steps"]
    print(f"real-time pacing, h = {man['step_size_s'] * 1e3:g} ms, RTF {args.rtf}, {args.stop:g} s simulated, "
          f"{args.controller}, {n} steps:")
    print(f"  lateness p50 {rt['lateness_p50_us']:.0f} us | p99 {rt['lateness_p99_us']:.0f} us (target <= 200) | "
          f"max {rt['lateness_max_us']:.0f} us (target <= 2000)")
    print(f"  deadline misses (> {rt['miss_after_us']:.0f} us late): {rt['deadline_misses']} = "
          f"{100 * rt['deadline_misses'] / n:.3f} % (target <= 0.1 %); first at {rt['first_miss_times_s'][:5]}")
    print(f"  achieved RTF {rt['achieved_rtf']:.6f} (target within 0.1 % of {args.rtf}); "
          f"spin before each deadline {rt.get('spin_us', 200):.0f} us{stolen}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
