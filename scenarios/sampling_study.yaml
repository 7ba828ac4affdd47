# How a sampled controller implements the ISM's discontinuous term, and what it costs: the three
# implementations of v1 and CF, at h = 1 ms (the paper's) and 0.1 ms, on both of the paper's masses.
#   cosim compare scenarios/sampling_study.yaml     # the side-by-side report (16 runs, ~1 min)
#   cosim sweep scenarios/sampling_study.yaml       # the same runs as a campaign (runs.csv)
name: sampling_study
description: >
  ISM with v1 explicit, boundary_layer and implicit, and CF, at h = 1 ms and 0.1 ms, with the
  plant's moving mass 0.8 kg and 1.8 kg (controllers designed for 0.8 kg).
base: sampling_study_base.yaml
parameters:
  time.step: {values: [0.001, 0.0001]}
  plant.parameters.M: {values: [0.8, 1.8]}
seed: 0
