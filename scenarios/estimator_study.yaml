# Which estimator of v and a, with which parameters, for the ISM and CF on the rig
# (docs/robustness.md#the-estimator). The rig's sensing of robustness_sensors.yaml, each estimator
# setting with a healthy plant and with the 200 N load step; 7 x 2 points x 2 controllers = 28 runs
# of 1 s (~40 s):
#   cosim compare scenarios/estimator_study.yaml
name: estimator_study
description: >
  The filtered finite difference (cut-off 25 to 200 Hz) and Levant's differentiator (L = 1e4 to
  1e5 m/s3) estimating v and a from the sampled position, under the rig's sensing, for the ISM
  (implicit v1) and CF, on a healthy plant and with a 200 N load step at 0.85 s.
base: robustness_base.yaml
set:
  sensors:
    measured: [y, p_P, p_N]
    signals:
      y: {quantization: 1.0e-6}
      p_P: {noise_std: 500.0}
      p_N: {noise_std: 500.0}
parameters:
  sensors.estimator:
    values:
      - {kind: finite_difference, cutoff_Hz: 25.0}
      - {kind: finite_difference, cutoff_Hz: 50.0}
      - {kind: finite_difference, cutoff_Hz: 100.0}
      - {kind: finite_difference, cutoff_Hz: 200.0}
      - {kind: levant, L: 1.0e+4, substeps: 10}
      - {kind: levant, L: 3.0e+4, substeps: 10}
      - {kind: levant, L: 1.0e+5, substeps: 10}   # L above the plant's largest |d3y/dt3|, ~1e5 m/s3
  events:
    values:
      - []
      - [{at: 0.85, target: plant.F_load, action: set, value: 200.0}]
seed: 0
