# Campaign: the pass rate of the robustness criteria (robustness_base.yaml) against the position
# sensor's noise and the size of the piston-seal leak, under the rig's sensing of
# robustness_sensors.yaml. 6 x 7 points x 2 controllers = 84 runs of 1 s (~15 s on 2 workers):
#   cosim sweep scenarios/sweep_noise_leak.yaml --workers 2
# figures/passrate_vs_<parameter>.png: the pass-rate curve per controller (docs/robustness.md).
name: sweep_noise_leak
description: >
  Position-sensor noise (0 to 60 um standard deviation, on top of the 1 um quantisation) against a
  piston-seal leak from 0.6 s (0 to 0.8 dm3/(s.bar)), for the ISM (implicit v1) and CF with v and a
  estimated from the position.
base: robustness_base.yaml
set:
  sensors:
    measured: [y, p_P, p_N]
    estimator: {kind: finite_difference, cutoff_Hz: 50.0}
    signals:
      y: {quantization: 1.0e-6}
      p_P: {noise_std: 500.0}
      p_N: {noise_std: 500.0}
  events:
    - {at: 0.6, target: plant.C_leak_PN, action: set, value: 0.0}   # its value is swept (m3/(s.Pa))
parameters:
  sensors.signals.y.noise_std: {values: [0.0, 1.0e-5, 2.0e-5, 3.0e-5, 4.0e-5, 6.0e-5]}
  events[0].value: {values: [0.0, 1.0e-9, 2.0e-9, 3.0e-9, 4.0e-9, 6.0e-9, 8.0e-9]}
seed: 0
