"""Real-time pacing: lateness of the send to the controller at h = 1 ms, RTF 1.0, 10 s simulated.

    .venv/bin/python bench/bench_realtime.py [--stop 10] [--rtf 1.0] [--controller CF]

Runs `cosim run scenarios/nominal.yaml --realtime` (one controller, figures off) and prints p50,
p99 and max lateness, the deadline misses and the achieved real-time factor from manifest.json.
Targets (issue 14): p99 <= 200 us, max <= 2 ms, misses <= 0.1 % of the steps, RTF within 0.1 %.
A benchmark, not a test: it prints figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=10.0)
    ap.add_argument("--rtf", type=float, default=1.0)
    ap.add_argument("--controller", default="CF")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="bench-rt-"))
    cosim = Path(sys.executable).with_name("cosim")
    subprocess.run([str(cosim), "run", "scenarios/nominal.yaml", "--realtime", "--rtf", str(args.rtf),
                    "--controller", args.controller, "--quiet", "--out", str(out),
                    "--set", f"time.stop={args.stop}", "--set", "record.plots=false",
                    "--set", "record.mat=false"], check=True, cwd=ROOT)
    man = json.loads((out / "nominal" / args.controller / "manifest.json").read_text())
    rt = man["realtime"]
    n = rt["steps"]
    print(f"real-time pacing, h = {man['step_size_s'] * 1e3:g} ms, RTF {args.rtf}, {args.stop:g} s simulated, "
          f"{args.controller}, {n} steps:")
    print(f"  lateness p50 {rt['lateness_p50_us']:.0f} us | p99 {rt['lateness_p99_us']:.0f} us (target <= 200) | "
          f"max {rt['lateness_max_us']:.0f} us (target <= 2000)")
    print(f"  deadline misses (> {rt['miss_after_us']:.0f} us late): {rt['deadline_misses']} = "
          f"{100 * rt['deadline_misses'] / n:.3f} % (target <= 0.1 %); first at {rt['first_miss_times_s'][:5]}")
    print(f"  achieved RTF {rt['achieved_rtf']:.6f} (target within 0.1 % of {args.rtf})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
