# pcac_ros scenario: LQG with internal model, T_s = 5 s
# Paper: Richards et al., "PCAC for harmonic disturbance rejection", Section V, with the
# project defaults of docs/conventions.md. ROS 2 parameters file, read by every node
# (`ros2 run pcac_ros <node> --ros-args --params-file config/lqg_im_ts5.yaml`) and by `pcac-ros sim|run`.
# Parameters under /** are shared; /**/<node> sections hold that node's parameters only (in
# any namespace: -r __ns:=/NS keeps them).
/**:
  ros__parameters:
    controller: lqg
    sample_interval: 5.0
    duration: 400.0
    score_window: 100.0
    natural_frequency: 6.283185307179586   # w_n = 2 pi rad/s (51)
    damping_ratio: 0.01                    # zeta (51)
    substeps: 0                            # 0: N = max(10, ceil(T_s / 0.005 s))
    clock_mode: lockstep
/**/plant_sim:
  ros__parameters:
    input_timeout: 10.0
/**/disturbance:
  ros__parameters:
    # frequency: omitted -> the plant's peak-amplification frequency w_p = w_n sqrt(1 - 2 zeta^2)
    amplitude: 1.0
    phase: 0.0
/**/lqg_controller:
  ros__parameters:
    internal_model: true
    model_frequency_factor: 1.0            # alpha (docs/conventions.md); 1.0 = exact model
    control_weight: 1.0                    # R2
    measurement_noise: 1.0e-08             # V2 (D2 = 0 makes V2 singular)
    internal_model_noise: 1.0              # eps_im
# recorder: give the output file on the command line: -p bag_path:=bags/run.mcap
