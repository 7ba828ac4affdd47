"""Generate the servodistributor flow table ``plant_fmu/data/valve_flow_table.csv``.

Usage::

    python -m plant_fmu.make_flow_table [--out PATH] [--C-max 2.4] [--b 0.3] [--leak 0.015]

Physical valve model (a three-way spool valve, one per chamber), two restrictions in series with
the chamber port:

* passage ``S`` supply -> chamber, opening with u > 0;
* passage ``E`` chamber -> exhaust, opening with u < 0.

Each restriction follows ISO 6358 with sonic conductance C(u) [m3/(s.Pa)] and critical pressure
ratio b(u)::

    qm = C * rho0 * p_up * sqrt(T0 / T_up) * phi(p_down / p_up)
    phi(r) = 1                                    r <= b          (choked)
    phi(r) = sqrt(1 - ((r - b) / (1 - b))**2)     b < r <= r_lam  (subsonic)
    phi(r) = phi(r_lam) * (1 - r) / (1 - r_lam)   r_lam < r <= 1  (laminar, linear near r = 1)

with rho0 = 1.185 kg/m3 and T0 = 293.15 K (ISO 6358 reference). The laminar region removes the
infinite slope of the square-root law at r = 1. phi is ``flow_table.phi_iso6358``, the function the
plant's leak orifices use. The spool opening gives::

    C_S(u) = sqrt(C_leak**2 + (C_max**2 - C_leak**2) * max(u / u_max, 0)**2)
    C_E(u) = C_S(-u)

so at null (u = 0) both passages leak with C_leak (a critical-centre spool with worn edges), and
the conductance grows to C_max at full opening, with a continuous slope everywhere.

File format (plain CSV, ``#`` comment lines first)::

    # p_ref_Pa = 700000.0
    # T_ref_K = 293.15
    u_V,ratio,qm_S_kg_s,qm_E_kg_s
    -10.0,0.0,<flow>,<flow>
    ...

Rows cover a full rectangular grid (every u with every ratio, u major, both ascending; the grids
may be non-uniform). ``ratio`` is p_down / p_up in [0, 1], and must include 0 and 1. ``qm_S``/``qm_E``
are the mass flows [kg/s] through each passage at the reference upstream pressure ``p_ref`` and
temperature ``T_ref``. The plant scales them by (p_up / p_ref) * sqrt(T_ref / T_up), the ISO 6358
law, so the same table serves any supply pressure. Measured data can replace this file as long as
it keeps this layout (qm must be 0 at ratio = 1).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .flow_table import R_LAM, RHO0, T0
from .flow_table import phi_iso6358 as _phi

DEFAULT_OUT = Path(__file__).parent / "data" / "valve_flow_table.csv"


def phi_iso6358(r: np.ndarray, b: float, r_lam: float) -> np.ndarray:
    """ISO 6358 flow function (``flow_table.phi_iso6358``) at each pressure ratio of r."""
    return np.array([_phi(float(x), float(b), float(r_lam)) for x in np.ravel(r)]).reshape(np.shape(r))


def conductance(x: np.ndarray, C_max: float, C_leak: float) -> np.ndarray:
    """Sonic conductance [m3/(s.Pa)] of the supply passage at relative opening x = u/u_max."""
    xp = np.clip(x, 0.0, None)
    return np.sqrt(C_leak**2 + (C_max**2 - C_leak**2) * xp**2)


def default_grids(u_max: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Grids of the table: u [V] denser near null, ratio denser near 1."""
    u = np.unique(np.round(np.concatenate([
        np.linspace(-u_max, u_max, 41),
        np.linspace(-0.1 * u_max, 0.1 * u_max, 41),
    ]), 12))
    ratio = np.unique(np.round(np.concatenate([
        np.linspace(0.0, 0.96, 49),
        np.linspace(0.96, 0.99, 13),
        np.linspace(0.99, 1.0, 21),
    ]), 12))
    return u, ratio


def make_table(C_max_dm3_s_bar: float = 2.4, b: float = 0.3, leak: float = 0.015,
               r_lam: float = R_LAM, p_ref: float = 7.0e5, T_ref: float = T0,
               u_max: float = 10.0):
    """Return (u, ratio, qm_S, qm_E) on the default grids; qm arrays have shape (nu, nr)."""
    C_max = C_max_dm3_s_bar * 1e-3 / 1e5  # dm3/(s.bar) -> m3/(s.Pa)
    C_leak = leak * C_max
    u, ratio = default_grids(u_max)
    x = u / u_max
    phi = phi_iso6358(ratio, b, r_lam)
    scale = RHO0 * p_ref * np.sqrt(T0 / T_ref)
    qm_S = scale * conductance(x, C_max, C_leak)[:, None] * phi[None, :]
    qm_E = scale * conductance(-x, C_max, C_leak)[:, None] * phi[None, :]
    return u, ratio, qm_S, qm_E, p_ref, T_ref


def write_table(path: Path, u, ratio, qm_S, qm_E, p_ref: float, T_ref: float, note: str = "") -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Servodistributor flow table for plant_fmu (see plant_fmu/make_flow_table.py)",
        f"# {note}" if note else "# generated from the ISO 6358 valve model",
        f"# p_ref_Pa = {p_ref!r}",
        f"# T_ref_K = {T_ref!r}",
        "u_V,ratio,qm_S_kg_s,qm_E_kg_s",
    ]
    for i, ui in enumerate(u):
        for j, rj in enumerate(ratio):
            lines.append(f"{float(ui):.12g},{float(rj):.12g},{float(qm_S[i, j]):.12g},{float(qm_E[i, j]):.12g}")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--C-max", type=float, default=2.4, help="sonic conductance at full opening, dm3/(s.bar)")
    ap.add_argument("--b", type=float, default=0.3, help="critical pressure ratio")
    ap.add_argument("--leak", type=float, default=0.015, help="null-leakage conductance / C_max")
    ap.add_argument("--r-lam", type=float, default=R_LAM, help="start of the laminar region")
    ap.add_argument("--p-ref", type=float, default=7.0e5, help="reference upstream pressure, Pa")
    args = ap.parse_args(argv)
    u, ratio, qm_S, qm_E, p_ref, T_ref = make_table(args.C_max, args.b, args.leak, args.r_lam, args.p_ref)
    note = (f"ISO 6358 model: C_max = {args.C_max} dm3/(s.bar), b = {args.b}, "
            f"C_leak/C_max = {args.leak}, laminar above ratio {args.r_lam}")
    write_table(args.out, u, ratio, qm_S, qm_E, p_ref, T_ref, note)
    print(f"wrote {args.out}: {len(u)} x {len(ratio)} grid, max flow {qm_S.max() * 1e3:.2f} g/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
