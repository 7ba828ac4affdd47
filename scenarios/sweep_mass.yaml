# Campaign: the plant's moving mass from the nominal 0.8 kg to 2.0 kg, both controllers unchanged
# (designed for 0.8 kg). M = 0.8 and M = 1.8 are the paper's two cases (nominal.yaml and
# robustness_mass.yaml). Run with: cosim sweep scenarios/sweep_mass.yaml --workers 2
name: sweep_mass
description: >
  Robustness to the moving mass: plant.parameters.M from 0.8 to 2.0 kg in 0.2 kg steps, ISM and CF
  keeping the design made for 0.8 kg.
base: nominal.yaml
controllers: [ISM, CF]
parameters:
  plant.parameters.M: {grid: {start: 0.8, stop: 2.0, step: 0.2}}
seed: 0
