# Robustness to the rig: the ISM (implicit) and CF with the rig's sensing, and with three plant
# faults, one at a time and all together, beside the same controllers with ideal sensing on a
# healthy plant (the nominal case). 2 x 5 points x 2 controllers = 20 runs of 1 s (~30 s):
#   cosim compare scenarios/robustness_sensors.yaml   # report.md: tables, disturbance rejection, figures
#   cosim sweep scenarios/robustness_sensors.yaml     # the same runs as a campaign (runs.csv)
# Every run carries the criteria of robustness_base.yaml; docs/robustness.md gives the results and
# why each bound is what it is.
name: robustness_sensors
description: >
  ISM (implicit v1) and CF under ideal sensing and the rig's sensing (position quantised at 1 um,
  pressure noise 500 Pa, v and a estimated from the sampled position), on a healthy plant, with a
  0.5 bar supply sag at 0.5 s, a piston-seal leak from 0.6 s, a 200 N load step at 0.85 s, and
  all three together.
base: robustness_base.yaml
parameters:
  sensors:
    values:
      - {}                                   # ideal: the plant's exact y, v, a, p_P, p_N, T_P, T_N
      - measured: [y, p_P, p_N]              # the rig: v and a are estimated in the controller's process
        estimator: {kind: finite_difference, cutoff_Hz: 50.0}   # chosen by estimator_study.yaml
        signals:
          y: {quantization: 1.0e-6}          # a 1 um encoder
          p_P: {noise_std: 500.0}            # Pa
          p_N: {noise_std: 500.0}
  events:
    values:
      - []                                   # a healthy plant
      # the supply drops from 7 to 6.5 bar (another consumer on the line) and stays there
      - [&sag {at: 0.5, target: plant.p_supply, action: bias, value: {value: -0.5, unit: bar}}]
      # a worn piston seal: a leak between the chambers of 0.05 dm3/(s.bar), about 2 % of the
      # valve's full opening (2.4) and as much as its null leakage (0.036)
      - [&leak {at: 0.6, target: plant.C_leak_PN, action: set, value: {value: 0.05, unit: dm3/(s.bar)}}]
      # a 200 N external force towards +y on the rod during the last hold at -16 mm
      - [&load {at: 0.85, target: plant.F_load, action: set, value: 200.0}]
      - [*sag, *leak, *load]
seed: 0
