# Monte Carlo over the eq. 30 uncertainties, applied to the PLANT while both controllers keep their
# design model (design_model of nominal.yaml: M = 0.8 kg, T = 293.15 K, 7 bar, the fitted flow).
#   dM         -> plant.parameters.M
#   dT         -> plant.parameters.T_supply (supply air temperature)
#   dphi, dpsi -> plant.parameters.flow_scale (a multiplicative error of the valve flow table)
#   supply     -> plant.parameters.p_supply
# 10 draws x 2 controllers = 20 runs of 1 s. Run with: cosim sweep scenarios/sweep_montecarlo.yaml
name: sweep_montecarlo
description: >
  Monte Carlo robustness study over the plant-model uncertainties of eq. 30 (mass, supply
  temperature, valve flow error, supply pressure); the controllers' design model is unchanged.
base: nominal.yaml
controllers: [ISM, CF]
parameters:
  plant.parameters.M: {distribution: uniform, low: 0.8, high: 1.8}
  plant.parameters.T_supply: {distribution: normal, mean: 293.15, std: 10.0, low: 273.15, high: 313.15}
  plant.parameters.flow_scale: {distribution: uniform, low: 0.85, high: 1.15}
  plant.parameters.p_supply: {distribution: normal, mean: 7.0e5, std: 0.2e5, low: 6.5e5, high: 7.5e5}
samples: 10
seed: 2006
