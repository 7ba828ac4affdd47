# The base of the robustness studies (robustness_sensors.yaml, estimator_study.yaml,
# sweep_sensors_leak.yaml): the paper's nominal case (0.8 kg) with ideal sensing and no fault, for
# the ISM sampled implicitly and CF. On its own it is the "nominal" point the studies set the
# rig's sensing and the faults beside.
name: robustness
description: >
  The paper's nominal case with ideal sensing and a healthy plant, for the ISM with its
  discontinuous term sampled implicitly (docs/controller.md) and CF; the studies add the rig's
  sensing and the faults (docs/robustness.md).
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
  - name: ISM_implicit
    ism: {tF: 0.2, Q: [1.0, 1.0, 1.0], xi: 0.7, omega_n: 190.0, alpha: 1.0e5, v1: implicit}
    criteria:
      convergence_time_s: {max: 0.21}        # the design's tF + 10 ms (the paper's claim)
      overshoot_percent: {max: 1.0}          # "without overshoot" (the paper's claim)
      steady_state_max_error_m: {max: 2.1e-3}   # 0.29 mm healthy hold + 2F/k = 1.82 mm for the load step
      u_total_variation_V: {max: 600.0}      # 5x below the explicit law's 3002 V/s: no chattering
      max_abs_u_V: {max: 10.0}               # the valve's range (the paper's claim; known deviation)
      pressure_min_Pa: {min: 1.05e5}         # no pressure saturation: above the exhaust ...
      pressure_max_Pa: {max: 6.95e5}         #   ... and below the supply
  - name: CF
    cf: {overshoot_percent: 4.6}
    criteria:
      convergence_time_s: {max: 0.15}        # the paper's CF
      overshoot_percent: {max: 10.0}         # the paper's CF
      steady_state_max_error_m: {max: 2.0e-3}   # 0.14 mm healthy hold + 2F/k = 1.82 mm
      u_total_variation_V: {max: 600.0}
      pressure_min_Pa: {min: 1.05e5}
      pressure_max_Pa: {max: 6.95e5}
record: {every: 1, mat: false, plots: false}
known_deviations:
  ISM_implicit.max_abs_u_V:
    {value: 21.0, tolerance: 0.4, reason: "the 75 ms moves need more flow than +-10 V opens", evidence: "docs/reproduction.md#valve-capacity"}
