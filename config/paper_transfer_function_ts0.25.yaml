# pcac_ros scenario: the paper plant (51)-(53) given as a transfer function G(s) = w_n^2 / (s^2 (s^2 + 2 zeta w_n s + w_n^2)), T_s = 0.25 s.
# The same numbers as config/<controller>_ts0.25.yaml with plant_model: paper (docs/plants.md).
# Choose the controller with --param controller=lqg|pcac|open_loop (and internal_model=true).
# ROS 2 parameters file: `ros2 run pcac_ros <node> --ros-args --params-file <this file>`.
/**:
  ros__parameters:
    controller: pcac
    sample_interval: 0.25
    duration: 400.0
    score_window: 100.0
    clock_mode: lockstep
    plant_model: transfer_function
    # descending powers of s; w_n = 2 pi rad/s, zeta = 0.01; the disturbance is matched
    plant_num: [39.47841760435743]
    plant_den: [1.0, 0.12566370614359174, 39.47841760435743, 0.0, 0.0]
plant_sim:
  ros__parameters:
    input_timeout: 10.0
disturbance:
  ros__parameters:
    frequency: 6.2825569572298              # w_p = w_n sqrt(1 - 2 zeta^2)
    amplitude: 1.0
    phase: 0.0
lqg_controller:
  ros__parameters:
    internal_model: false
    internal_model_frequency: 6.2825569572298   # w_p
    model_frequency_factor: 1.0
pcac_controller:
  ros__parameters:
    model_order: 20
    horizon: 50
