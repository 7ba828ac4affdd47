# The paper's nominal case with the ISM's discontinuous part discretised implicitly (Acary-Brogliato, docs/controller.md), same gain and 1 ms sampling.
name: nominal_implicit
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
    ism: {tF: 0.2, Q: [1.0, 1.0, 1.0], xi: 0.7, omega_n: 190.0, alpha: 1.0e5, v1: implicit}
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
# What the implicit ISM does not reach on this plant, accepted as the value measured here (1 s runs)
# with a tolerance, a reason and the evidence; `cosim compare` fails when a value leaves its band.
# The implicit law meets convergence at tF and "no overshoot" here (docs/reproduction.md#the-sampling-study).
known_deviations:
  ISM.steady_state_max_error_m:
    {value: 0.288e-3, tolerance: 0.01e-3, reason: "slow stick-slip hunting of the carriage against the dry friction on the holds, not sampling (1.9 um on the design model)", evidence: "docs/reproduction.md#the-sampling-study"}
  ISM.max_abs_u_V:
    {value: 20.96, tolerance: 0.3, reason: "the 75 ms moves need more flow than +-10 V opens", evidence: "docs/reproduction.md#valve-capacity"}
  CF.max_abs_u_V:
    {value: 48.7, tolerance: 0.1, reason: "K_y times the 16 mm initial error at t = 0", evidence: "docs/reproduction.md#valve-capacity"}
