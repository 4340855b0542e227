# Scripted experiments for `shimmy run-experiment` (shimmy_ros.analysis.experiment, nodes/experiment_runner.py).
# Each run sweeps the speed list; at each step the runner sets simulation.speed and nes.enabled on
# chassis_sim (parameter services), kicks one wheel (service /chassis_sim/kick) and dwells.
# Times are simulation seconds; SI units; wheel order FL, FR, RL, RR.
default: demo
experiments:
  demo:
    description: >-
      Short demo (630 s of simulation time, about 70 s wall at 10x real time): up and down
      14 -> 26 -> 14 m/s. NES on with a small kick (0.002 rad: the low, effective NES solution), NES on with a large kick (0.02 rad:
      the high LCO that coexists with it), NES off.
    speeds: {start: 14.0, stop: 26.0, step: 4.0, return: true}
    dwell: 30.0          # s per step
    transient: 10.0      # s discarded by the analysis after each step's kick
    kick: {wheel: FL, d_steer_angle: 0.02, d_steer_rate: 0.0, every_step: true}
    runs:
      - {name: nes_small_kick, nes: true, kick: {d_steer_angle: 0.002}}
      - {name: nes_large_kick, nes: true}
      - {name: no_nes, nes: false}
    reset_between_runs: true
    sim: {publish_rate: 100.0, max_real_time_factor: 10.0}
    parameters:
      simulation: {initial_steer_angle: [0.0, 0.0, 0.0, 0.0]}
  sweep:
    description: >-
      Full sweep 10 -> 32 -> 10 m/s in 2 m/s steps, 15 s per step, a 0.02 rad kick on FL at each
      step, with and without NES (690 s of simulation time).
    speeds: {start: 10.0, stop: 32.0, step: 2.0, return: true}
    dwell: 15.0
    transient: 8.0
    kick: {wheel: FL, d_steer_angle: 0.02, d_steer_rate: 0.0, every_step: true}
    runs:
      - {name: nes, nes: true}
      - {name: no_nes, nes: false}
    reset_between_runs: true
    sim: {publish_rate: 100.0, max_real_time_factor: 10.0}
    parameters:
      simulation: {initial_steer_angle: [0.0, 0.0, 0.0, 0.0]}
  smoke:
    description: Two speeds, NES on and off (80 s of simulation time); used by the tests.
    speeds: [18.0, 22.0]
    dwell: 20.0
    transient: 8.0
    kick: {wheel: FL, d_steer_angle: 0.02, d_steer_rate: 0.0, every_step: false}
    runs:
      - {name: nes, nes: true, kick: {d_steer_angle: 0.002}}
      - {name: no_nes, nes: false}
    reset_between_runs: true
    sim: {publish_rate: 100.0, max_real_time_factor: 10.0}
    parameters:
      simulation: {initial_steer_angle: [0.0, 0.0, 0.0, 0.0]}
