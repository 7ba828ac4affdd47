# The paper's nominal case (Girin et al., CDC 2006, Fig. 3-5): M = 0.8 kg, ISM against CF.
name: nominal
description: >
  Nominal case: moving mass 0.8 kg, the mass the controllers are designed for. The reference
  starts at -16 mm with the carriage at mid-stroke (s(0) = 16 mm), then moves to +16 mm and back
  in 75 ms quintic moves.
paper_case: nominal
plant:
  fmu: builtin
  parameters:
    M: 0.8
time: {start: 0.0, stop: 1.0, step: 0.001}
reference: paper
controller_delay_steps: 0
seed: 0
design_model:
  M: 0.8
metrics:
  convergence_band_percent: 2.0
  steady_state_windows: [[0.25, 0.30], [0.475, 0.65], [0.825, 1.0]]
controllers:
  - name: ISM
    ism: {tF: 0.2, Q: [1.0, 1.0, 1.0], xi: 0.7, omega_n: 190.0, alpha: 1.0e5}   # v1: explicit (the paper)
    criteria:                          # the paper's claims for ISM (section IV-B, Fig. 3-6)
      convergence_time_s: {max: 0.21}  # "converges ... in 0.2 s (the stated convergence time tF)"
      overshoot_percent: {max: 1.0}    # "without overshoot"
      steady_state_max_error_m: {max: 0.18e-3}   # paper's table (Fig. 3 / Fig. 6)
      max_abs_u_V: {max: 10.0}         # "control input is realistic" (Fig. 5, within the +-10 V range)
      pressure_min_Pa: {min: 1.05e5}   # "no pressure saturation" (Fig. 4): never down to the exhaust
      pressure_max_Pa: {max: 6.95e5}   #   ... nor up to the supply
  - name: CF
    cf: {overshoot_percent: 4.6}       # Ackermann pole placement for 4.6 % overshoot, as in the paper
    criteria:                          # no worse than the paper's CF (its table), within the valve's range
      convergence_time_s: {max: 0.15}
      overshoot_percent: {max: 10.0}
      steady_state_max_error_m: {max: 0.16e-3}
      max_abs_u_V: {max: 10.0}
      pressure_min_Pa: {min: 1.05e5}
      pressure_max_Pa: {max: 6.95e5}
record: {every: 1, mat: true, plots: true}
# Paper claims that do not hold on our plant: each is accepted as the value measured here, with a
# tolerance, a reason and the evidence (docs/reproduction.md). `cosim compare` fails when a value
# leaves its band, in either direction (docs/scenarios.md#known-deviations). The tolerances cover the
# difference between these 1 s runs and the 0.4 s runs of tests/test_compare.py, with margin for
# floating-point differences between machines, and stay below what a 1 % change of the plant's mass
# moves (docs/reproduction.md#how-the-accepted-bands-were-chosen).
known_deviations:
  ISM.convergence_time_s:
    {value: .nan, tolerance: 0, reason: "the 1 ms sampled sign(sigma) chatters by about 1 mm, beyond the 0.32 mm band", evidence: "docs/reproduction.md#ism-at-1-ms"}
  ISM.overshoot_percent:
    {value: 7.35, tolerance: 0.1, reason: "the same chattering, about 7 % of s(0)", evidence: "docs/reproduction.md#ism-at-1-ms"}
  ISM.steady_state_max_error_m:
    {value: 1.08e-3, tolerance: 0.05e-3, reason: "the same chattering on the holds", evidence: "docs/reproduction.md#ism-at-1-ms"}
  ISM.max_abs_u_V:
    {value: 21.8, tolerance: 0.3, reason: "the 75 ms moves need more flow than +-10 V opens", evidence: "docs/reproduction.md#valve-capacity"}
  CF.max_abs_u_V:
    {value: 48.7, tolerance: 0.1, reason: "K_y times the 16 mm initial error at t = 0", evidence: "docs/reproduction.md#valve-capacity"}
