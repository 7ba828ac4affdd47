# The paper's nominal case sampled ten times faster (h = 0.1 ms): the evidence that the ISM's
# results in the paper need a faster controller than the 1 ms it states (docs/reproduction.md).
name: nominal_fast_sampling
description: >
  The nominal case (M = 0.8 kg) with both controllers sampled at 0.1 ms instead of 1 ms.
plant:
  fmu: builtin
  parameters:
    M: 0.8
time: {start: 0.0, stop: 1.0, step: 0.0001}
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
record: {every: 10, mat: true, plots: true}   # keep 1 ms samples in the files
# Paper claims that do not hold on our plant, accepted as the values measured here with a tolerance
# (docs/reproduction.md; docs/scenarios.md#known-deviations): `cosim compare` fails outside the band.
known_deviations:
  ISM.max_abs_u_V:
    {value: 21.9, tolerance: 0.3, reason: "the 75 ms moves need more flow than +-10 V opens", evidence: "docs/reproduction.md#valve-capacity"}
  CF.max_abs_u_V:
    {value: 48.7, tolerance: 0.1, reason: "K_y times the 16 mm initial error at t = 0", evidence: "docs/reproduction.md#valve-capacity"}
