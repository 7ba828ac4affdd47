"""The shipped scenarios' simulated time series, bit for bit, against stored digests.

Speed work (docs/master.md, "The per-step path") must not move a single number: this test runs
scenarios/nominal.yaml and scenarios/robustness_mass.yaml in full (1 s, figures and .mat off) and
compares every column of every run's timeseries.csv but ``compute_us`` (the controller's wall
time) with the sha256 of that column's float64 values, stored in tests/reference/digests.json.
The digests were taken from the results of main at 41c2c85 (/work/baseline on the team's
machine); to store them again from a results folder:

    .venv/bin/python tests/test_reference_series.py RESULTS_DIR

A transport may not change a number either (tests/test_link_transports.py).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DIGESTS = ROOT / "tests" / "reference" / "digests.json"
SCENARIOS = ("nominal", "robustness_mass")
IGNORED = {"compute_us"}


def series_digests(csv_path: Path) -> dict:
    """{"rows": n, "columns": {name: sha256 of the column's float64 values}} of one timeseries.csv."""
    with open(csv_path) as f:
        names = f.readline().strip().split(",")
    data = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64)
    cols = {n: hashlib.sha256(np.ascontiguousarray(data[:, i]).astype("<f8").tobytes()).hexdigest()
            for i, n in enumerate(names) if n not in IGNORED}
    return {"rows": int(data.shape[0]), "columns": cols}


def results_digests(root: Path) -> dict:
    return {str(p.parent.relative_to(root)): series_digests(p)
            for sc in SCENARIOS for p in sorted((root / sc).glob("*/timeseries.csv"))}


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_shipped_scenario_is_bit_identical(scenario, tmp_path):
    stored = json.loads(DIGESTS.read_text())
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", f"scenarios/{scenario}.yaml", "--quiet",
                        "--out", str(tmp_path), "--set", "record.plots=false", "--set", "record.mat=false"],
                       cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    runs = {k: v for k, v in stored.items() if k.startswith(scenario + "/")}
    assert runs, f"no stored digests for {scenario}"
    for run, ref in runs.items():
        got = series_digests(tmp_path / run / "timeseries.csv")
        assert got["rows"] == ref["rows"], f"{run}: {got['rows']} rows, the reference has {ref['rows']}"
        assert set(got["columns"]) == set(ref["columns"]), \
            f"{run}: columns {sorted(set(got['columns']) ^ set(ref['columns']))} added or missing"
        moved = [c for c in ref["columns"] if got["columns"][c] != ref["columns"][c]]
        assert not moved, (f"{run}: the simulated series moved in {', '.join(moved)} (compare with "
                           f"/work/tools/same_series.py against the baseline results)")


def test_digest_names_the_column_that_moves(tmp_path):
    """The digest sees a change of one ulp in one value, and only in that column."""
    rows = "time,y,compute_us\n0,0.016,3.1\n0.001,0.015999999996048949,2.2\n"
    a = tmp_path / "a.csv"
    a.write_text(rows)
    b = tmp_path / "b.csv"
    y = float(np.nextafter(0.015999999996048949, 1.0))
    b.write_text(f"time,y,compute_us\n0,0.016,9.9\n0.001,{y!r},2.2\n")
    da, db = series_digests(a), series_digests(b)
    assert "compute_us" not in da["columns"]
    assert da["columns"]["time"] == db["columns"]["time"]
    assert da["columns"]["y"] != db["columns"]["y"]


if __name__ == "__main__":
    src = Path(sys.argv[1])
    DIGESTS.write_text(json.dumps(results_digests(src), indent=1, sort_keys=True) + "\n")
    print(f"wrote {DIGESTS} from {src}")
