"""`cosim compare`: exit codes, the report's contents, known deviations, and the reference check.

Runs are shortened to 0.35 s (convergence and the start of the first move) to keep the file fast;
the criteria and claims are evaluated on those runs exactly as on full ones.
"""

import json
from pathlib import Path

import pytest

from cosim.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCEN = [str(ROOT / "scenarios" / "nominal.yaml"), str(ROOT / "scenarios" / "robustness_mass.yaml")]
SHORT = ["--set", "time.stop=0.35", "--set", "record.mat=false", "--set", "metrics.steady_state_windows=[[0.25, 0.30]]"]


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp")
    rc = main(["compare", *SCEN, "--out", str(out), "--quiet", *SHORT, "--save-reference", str(out / "ref")])
    return rc, out


def test_shipped_comparison_passes_with_known_deviations_reported(shipped):
    rc, out = shipped
    assert rc == 0
    report = (out / "report.md").read_text()
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["passed"] is True
    rows = {(r["scenario"], r["controller"]): r for r in doc["rows"]}
    assert set(rows) == {("nominal", "ISM"), ("nominal", "CF"), ("robustness_mass", "ISM"), ("robustness_mass", "CF")}
    for (scen, ctrl), row in rows.items():
        assert f"| {scen} | {ctrl} |" in report
        for c in row["criteria"]:
            assert f"| {scen} | {ctrl} | {c['metric']} |" in report
            assert c["passed"] or c["known_deviation"], c
    # the paper's numbers sit beside ours, and every figure is embedded
    assert "(0.18)" in report and "(0.65)" in report
    for fig in doc["figures"]:
        assert (out / fig).is_file() and f"]({fig})" in report
    assert any("known deviation" in line for line in report.splitlines())
    assert {c["id"] for c in doc["paper_claims"]} == {"cf_overshoot_grows_with_mass",
                                                      "ism_steady_state_error_less_sensitive_to_mass"}


def test_broken_controller_fails_and_names_the_criterion(tmp_path, capsys):
    rc = main(["compare", SCEN[0], "--out", str(tmp_path), "--quiet", *SHORT,
               "--set", "controllers.CF.cf.gains={K_y: 0.0, K_v: 0.0, K_a: 0.0}"])
    assert rc == 1
    report = (tmp_path / "report.md").read_text()
    assert report.startswith("# ISM vs classical feedback: comparison report — FAIL")
    assert "| nominal | CF | convergence_time_s | — | <= 0.3 | **FAIL** |" in report


def test_alpha_zero_is_reported_against_the_ism_criteria(tmp_path):
    main(["compare", SCEN[0], "--out", str(tmp_path), "--quiet", *SHORT, "--set", "controllers.ISM.ism.alpha=0"])
    doc = json.loads((tmp_path / "comparison.json").read_text())
    ism = next(r for r in doc["rows"] if r["controller"] == "ISM")
    assert ism["complete"] and ism["criteria"]


def test_input_error_exits_2_and_writes_nothing(tmp_path, capsys):
    rc = main(["compare", SCEN[0], "--out", str(tmp_path / "o"), "--set", "controllers.ISM.ism.alpha=-1"])
    assert rc == 2
    assert "controllers[0].ism.alpha" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_reference_check_reports_largest_deviation(shipped, tmp_path):
    _, out = shipped
    ref = out / "ref"
    rc = main(["compare", SCEN[0], "--out", str(tmp_path / "same"), "--quiet", *SHORT, "--reference", str(ref)])
    assert rc == 0
    doc = json.loads((tmp_path / "same" / "comparison.json").read_text())
    for row in doc["rows"]:
        sig = row["reference"]["signals"]
        assert set(sig) >= {"y", "p_P", "p_N"}
        # the stored reference keeps 9 significant digits: the same run deviates only by rounding
        assert all(s["max_deviation"] <= 1e-3 * s["band"] for s in sig.values()), sig
    # a heavier plant shifts the response: the regression check catches it and names the signal
    rc = main(["compare", SCEN[0], "--out", str(tmp_path / "shifted"), "--quiet", *SHORT,
               "--reference", str(ref), "--set", "plant.parameters.M=1.2"])
    assert rc == 1
    report = (tmp_path / "shifted" / "report.md").read_text()
    assert "## Regression against stored reference time series" in report
    assert "| nominal | CF | y |" in report and "**FAIL**" in report
