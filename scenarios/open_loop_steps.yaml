# Open loop: drive the servodistributors directly (identification, or checking a vendor FMU).
name: open_loop_steps
description: >
  Voltage steps and a ramp on u_P with u_N = -u_P mirrored by hand; no controller. Useful to see
  the valve and chamber dynamics, or to compare a vendor FMU against the built-in plant.
plant:
  fmu: builtin
  parameters: {M: 0.8}
time: {start: 0.0, stop: 0.6, step: 0.001}
open_loop:
  name: steps
  u_P: {type: step, time: 0.1, before: 0.0, after: 1.5}
  u_N: {type: step, time: 0.1, before: 0.0, after: -1.5}
record: {mat: false, plots: true}
