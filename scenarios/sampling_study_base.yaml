# The base of scenarios/sampling_study.yaml: the paper's nominal case with the three discrete-time
# implementations of the ISM's discontinuous term v1 side by side, and CF beside them. The study
# varies the plant's mass and the sampling step; this file alone is the 0.8 kg, 1 ms point.
name: sampling_study
description: >
  The ISM with v1 sampled three ways (explicit -alpha sign(sigma_k), boundary layer
  -alpha sat(sigma_k / phi), implicit backward Euler), at the paper's alpha = 1e5, and CF, on the
  paper's reference. No acceptance criteria: the study measures; `cosim compare` reports which of
  the paper's claims each implementation meets (docs/reproduction.md#the-sampling-study).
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
  - name: ISM_explicit
    ism: {tF: 0.2, Q: [1.0, 1.0, 1.0], xi: 0.7, omega_n: 190.0, alpha: 1.0e5, v1: explicit}
  - name: ISM_boundary_layer
    # phi = 100 m/s2 = alpha h at 1 ms: the linear region the explicit law jumps across in one sample
    ism: {tF: 0.2, Q: [1.0, 1.0, 1.0], xi: 0.7, omega_n: 190.0, alpha: 1.0e5, v1: boundary_layer, phi: 100.0}
  - name: ISM_implicit
    ism: {tF: 0.2, Q: [1.0, 1.0, 1.0], xi: 0.7, omega_n: 190.0, alpha: 1.0e5, v1: implicit}
  - name: CF
    cf: {overshoot_percent: 4.6}
record: {every: 1, mat: false, plots: false}
