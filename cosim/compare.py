"""``cosim compare``: run every controller of every scenario, set our metrics beside the paper's,
check the acceptance criteria and the paper's cross-case claims, and write report.md,
comparison.json and figures. Exit 0 when everything holds, 1 when anything fails."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .errors import CosimError, SimulationFault
from .recording import read_timeseries, sanitize, utc_now, write_json_atomic

# The paper's published results (its Figures 3 and 6; DESIGN.md). None: not given.
PAPER = {
    ("nominal", "ISM"): {"convergence_time_s": 0.2, "overshoot_percent": 0.0, "steady_state_max_error_m": 0.18e-3},
    ("nominal", "CF"): {"convergence_time_s": 0.15, "overshoot_percent": 10.0, "steady_state_max_error_m": 0.16e-3},
    ("robustness_mass", "ISM"): {"convergence_time_s": 0.2, "overshoot_percent": 0.0, "steady_state_max_error_m": 0.3e-3},
    ("robustness_mass", "CF"): {"convergence_time_s": None, "overshoot_percent": 19.0, "steady_state_max_error_m": 0.65e-3},
}

# Signals checked against stored reference time series, with their tolerance bands (SI units).
REFERENCE_BANDS = {"y": 2e-5, "e": 2e-5, "p_P": 2e3, "p_N": 2e3}


def _fmt(v, scale=1.0, digits=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v * scale:.{digits}g}" if abs(v * scale) >= 1e-3 or v == 0 else f"{v * scale:.2e}"


def paper_claims(rows: list[dict], known: dict[str, str] | None = None) -> list[dict]:
    """The paper's cross-case claims, checked when both of its cases were run."""
    known = known or {}
    by = {(r["paper_case"], r["controller"]): r for r in rows if r.get("paper_case")}
    need = [("nominal", "CF"), ("robustness_mass", "CF"), ("nominal", "ISM"), ("robustness_mass", "ISM")]
    if not all(k in by and by[k]["complete"] for k in need):
        return []
    m = {k: by[k]["metrics"] for k in need}
    cf_os = (m[("nominal", "CF")]["overshoot_percent"], m[("robustness_mass", "CF")]["overshoot_percent"])
    d_ism = abs(m[("robustness_mass", "ISM")]["steady_state_max_error_m"] - m[("nominal", "ISM")]["steady_state_max_error_m"])
    d_cf = abs(m[("robustness_mass", "CF")]["steady_state_max_error_m"] - m[("nominal", "CF")]["steady_state_max_error_m"])
    claims = [
        {"id": "cf_overshoot_grows_with_mass", "claim": "CF overshoot grows with the mass (0.8 -> 1.8 kg)",
         "evidence": f"{cf_os[0]:.2f} % -> {cf_os[1]:.2f} %", "passed": bool(cf_os[1] > cf_os[0])},
        {"id": "ism_steady_state_error_less_sensitive_to_mass",
         "claim": "ISM's steady-state error changes less with the mass than CF's",
         "evidence": f"change ISM {d_ism * 1e3:.3f} mm vs CF {d_cf * 1e3:.3f} mm", "passed": bool(d_ism < d_cf)},
    ]
    for c in claims:
        c["known_deviation"] = known.get(c["id"])
    return claims


def _verdict(item) -> str:
    if item["passed"]:
        return "pass" + (" (listed as a known deviation, but holds now)" if item.get("known_deviation") else "")
    if item.get("known_deviation"):
        return f"FAIL — known deviation ({item['known_deviation']})"
    return "**FAIL**"


def check_reference(run_dir: Path, ref_dir: Path) -> dict:
    """Largest deviation per signal between a run and a stored (decimated) reference."""
    ref_file = ref_dir / "timeseries.csv"
    if not ref_file.is_file():
        return {"status": "missing", "file": str(ref_file), "passed": False, "signals": {}}
    ref = read_timeseries(ref_file)
    run = read_timeseries(run_dir / "timeseries.csv")
    out, ok = {}, True
    for sig, band in REFERENCE_BANDS.items():
        if sig not in ref or sig not in run:
            continue
        mine = np.interp(ref["time"], run["time"], run[sig])
        dev = float(np.max(np.abs(mine - ref[sig])))
        passed = dev <= band
        ok &= passed
        out[sig] = {"max_deviation": dev, "band": band, "passed": passed}
    return {"status": "compared", "file": str(ref_file), "passed": bool(ok), "signals": out}


def save_reference(run_dir: Path, ref_dir: Path, every: int = 5) -> None:
    data = read_timeseries(run_dir / "timeseries.csv")
    cols = ["time"] + [c for c in REFERENCE_BANDS if c in data] + ["u_P"]
    ref_dir.mkdir(parents=True, exist_ok=True)
    arr = np.column_stack([data[c][::every] for c in cols])
    np.savetxt(ref_dir / "timeseries.csv", arr, fmt="%.9g", delimiter=",", header=",".join(cols), comments="")


def compare(paths: list[str], overrides: list[str], out: Path, reference: str | None = None,
            progress: bool = True, save_reference_dir: str | None = None) -> int:
    from .api import run_scenario
    from .scenario import load_scenario

    scenarios = [load_scenario(p, overrides) for p in paths]  # all inputs checked before any run
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise CosimError("compare: two scenarios have the same name; results would overwrite each other")
    rows, faults = [], []
    for sc in scenarios:
        try:
            results = run_scenario(sc, out=out, progress=progress)
        except SimulationFault as e:
            results = getattr(e, "results", [])
            faults.append(str(e))
        by_name = {r.name: r for r in results}
        for spec in sc.controllers:
            res = by_name.get(spec.name)
            if res is None:
                rows.append({"scenario": sc.name, "controller": spec.name, "paper_case": sc.paper_case,
                             "complete": False, "error": "the run did not start (see Faults)", "metrics": {},
                             "criteria": [], "directory": None})
                continue
            row = {"scenario": sc.name, "controller": spec.name, "paper_case": sc.paper_case,
                   "complete": res.complete, "error": res.error, "metrics": res.metrics,
                   "criteria": res.criteria, "directory": str(res.directory)}
            if reference:
                row["reference"] = check_reference(res.directory, Path(reference) / sc.name / spec.name)
            if save_reference_dir and res.complete:
                save_reference(res.directory, Path(save_reference_dir) / sc.name / spec.name)
            rows.append(row)
    known = {k: v for sc in scenarios for k, v in sc.known_deviations.items()}
    claims = paper_claims(rows, known)
    out.mkdir(parents=True, exist_ok=True)
    figures = _figures(scenarios, rows, out)
    ok = lambda c: c["passed"] or bool(c.get("known_deviation"))  # noqa: E731
    passed = all(r["complete"] for r in rows) and all(ok(c) for r in rows for c in r["criteria"]) \
        and all(ok(c) for c in claims) and all(r.get("reference", {"passed": True})["passed"] for r in rows)
    n_known = sum(1 for r in rows for c in r["criteria"] if not c["passed"] and c.get("known_deviation")) + \
        sum(1 for c in claims if not c["passed"] and c.get("known_deviation"))
    doc = {"generated_utc": utc_now(), "scenarios": paths, "passed": passed, "known_deviations_failing": n_known,
           "rows": rows,
           "paper_claims": claims, "figures": [str(f.relative_to(out)) for f in figures]}
    write_json_atomic(out / "comparison.json", sanitize(doc))
    (out / "report.md").write_text(_report(rows, claims, figures, out, passed, faults, n_known))
    print(f"report: {out / 'report.md'}  ({'PASS' if passed else 'FAIL'})")
    return 0 if passed else 1


def _figures(scenarios, rows, out: Path) -> list[Path]:
    from .plots import fig_position, fig_pressures, fig_summary, fig_voltages

    figs = []
    for sc in scenarios:
        runs = {}
        for r in rows:
            if r["scenario"] == sc.name and r["directory"]:
                f = Path(r["directory"]) / "timeseries.csv"
                if f.is_file():
                    runs[r["controller"]] = read_timeseries(f)
        runs = {k: v for k, v in runs.items() if len(v["time"]) > 1}
        if not runs:
            continue
        figs.append(fig_position(runs, out / f"{sc.name}_position.png", f"{sc.name}: position and error"))
        figs.append(fig_pressures(runs, out / f"{sc.name}_pressures.png", f"{sc.name}: pressures and force"))
        figs.append(fig_voltages(runs, out / f"{sc.name}_voltages.png", f"{sc.name}: voltages"))
    if any(r["metrics"] for r in rows):
        figs.append(fig_summary(rows, out / "summary_metrics.png"))
    return figs


def _report(rows, claims, figures, out: Path, passed: bool, faults, n_known: int = 0) -> str:
    L = [f"# ISM vs classical feedback: comparison report — {'PASS' if passed else 'FAIL'}", ""]
    if n_known:
        L += [f"> **{n_known} checks of the paper's claims fail on our plant.** The scenarios list them as "
              "known deviations, with the evidence in docs/reproduction.md: they are reported as failing "
              "below and do not fail the gate; any other failure does.", ""]
    L += ["Our co-simulation (plant FMU + controllers in their own processes) beside the paper's "
          "published results (Girin et al., CDC 2006, Fig. 3 and Fig. 6).", ""]
    L += ["| scenario | controller | convergence [s] (paper) | overshoot [%] (paper) | "
          "steady-state max error [mm] (paper) | RMS error [mm] | max abs u [V] | p min–max [bar] | criteria |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        m = r["metrics"]
        p = PAPER.get((r.get("paper_case"), r["controller"]), {})
        crit = r["criteria"]
        n_kd = sum(1 for c in crit if not c["passed"] and c.get("known_deviation"))
        cstat = "incomplete" if not r["complete"] else (
            f"{sum(c['passed'] for c in crit)}/{len(crit)} pass" + (f", {n_kd} known dev." if n_kd else "")
            if crit else "none")

        def both(key, scale=1.0):
            ours = _fmt(m.get(key), scale)
            return f"{ours} ({_fmt(p.get(key), scale)})" if p else ours
        prange = f"{_fmt(m.get('pressure_min_Pa'), 1e-5)}–{_fmt(m.get('pressure_max_Pa'), 1e-5)}" if m else "—"
        L.append(f"| {r['scenario']} | {r['controller']} | {both('convergence_time_s')} | "
                 f"{both('overshoot_percent')} | {both('steady_state_max_error_m', 1e3)} | "
                 f"{_fmt(m.get('rms_error_m'), 1e3)} | {_fmt(m.get('max_abs_u_V'))} | {prange} | {cstat} |")
    L += ["", "## Acceptance criteria", "", "| scenario | controller | metric | value | bound | result |",
          "|---|---|---|---|---|---|"]
    for r in rows:
        if not r["complete"]:
            L.append(f"| {r['scenario']} | {r['controller']} | (run) | — | complete | **FAIL**: {r['error']} |")
        for c in r["criteria"]:
            L.append(f"| {r['scenario']} | {r['controller']} | {c['metric']} | {_fmt(c['value'], 1, 4)} | "
                     f"{c['bound']} | {_verdict(c)} |")
    if claims:
        L += ["", "## The paper's claims across cases", "", "| claim | evidence | result |", "|---|---|---|"]
        for c in claims:
            L.append(f"| {c['claim']} | {c['evidence']} | {_verdict(c)} |")
    refs = [r for r in rows if "reference" in r]
    if refs:
        L += ["", "## Regression against stored reference time series", "",
              "| scenario | controller | signal | largest deviation | band | result |", "|---|---|---|---|---|---|"]
        for r in refs:
            ref = r["reference"]
            if ref["status"] == "missing":
                L.append(f"| {r['scenario']} | {r['controller']} | — | reference missing: {ref['file']} | — | **FAIL** |")
            for sig, s in ref["signals"].items():
                L.append(f"| {r['scenario']} | {r['controller']} | {sig} | {s['max_deviation']:.3g} | "
                         f"{s['band']:.3g} | {'pass' if s['passed'] else '**FAIL**'} |")
    if faults:
        L += ["", "## Faults", ""] + [f"- {f}" for f in faults]
    L += ["", "## Figures", ""]
    for f in figures:
        L.append(f"![{f.stem}]({f.relative_to(out)})")
        L.append("")
    L += ["Metric definitions: docs/metrics.md. Where and why our figures differ from the paper's: "
          "docs/reproduction.md.", ""]
    return "\n".join(L)
