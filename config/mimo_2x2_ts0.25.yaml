# pcac_ros scenario: a 2-input 2-output plant with two lightly damped modes (docs/plants.md):
# two unit masses, each held by a spring k = (2 pi)^2 and coupled by a spring kc = 24.674011
# (modes at 1 Hz, in phase, and 1.5 Hz, in anti-phase), stiffness-proportional damping
# C = (0.02 / (2 pi)) K, so zeta = 0.01 and 0.015. Inputs: a force on each mass; outputs: the
# position of each mass. The disturbance acts on both masses (matched, l_w = 2: gains 1 and 0.5)
# at the first mode's peak frequency. Choose the controller with --param controller=...
/**:
  ros__parameters:
    controller: pcac
    sample_interval: 0.25
    duration: 400.0
    score_window: 100.0
    clock_mode: lockstep
    plant_model: state_space
    state_dim: 4                           # x = [x1, x2, v1, v2]
    input_count: 2
    output_count: 2
    disturbance_count: 2
    plant_A: [0.0, 0.0, 1.0, 0.0,
              0.0, 0.0, 0.0, 1.0,
              -64.15242860708082, 24.674011002723397, -0.20420352248333656, 0.07853981633974484,
              24.674011002723397, -64.15242860708082, 0.07853981633974484, -0.20420352248333656]
    plant_B: [0.0, 0.0,
              0.0, 0.0,
              1.0, 0.0,
              0.0, 1.0]
    plant_C: [1.0, 0.0, 0.0, 0.0,
              0.0, 1.0, 0.0, 0.0]
    plant_D1: []                           # empty: D1 = B (matched)
plant_sim:
  ros__parameters:
    input_timeout: 10.0
disturbance:
  ros__parameters:
    frequency: 6.2825569572298             # first mode: w_1 sqrt(1 - 2 zeta_1^2)
    amplitude: 1.0
    phase: 0.0
    channel_gains: [1.0, 0.5]              # on mass 1 and mass 2
    channel_phases: [0.0, 0.0]
lqg_controller:
  ros__parameters:
    internal_model: true
    internal_model_frequency: 6.2825569572298
    model_frequency_factor: 1.0
pcac_controller:
  ros__parameters:
    model_order: 20
    horizon: 50
