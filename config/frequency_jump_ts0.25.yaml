# pcac_ros scenario: frequency jump. The resonance scenario at T_s = 0.25 s; at change_time = 200 s
# the disturbance frequency drops by 20 %, from w_p to 0.8 w_p (phase-continuous, same amplitude).
# Run 500 s, RMS over the last 100 s. Compare controllers with --param controller=... (docs/plants.md).
# ROS 2 parameters file, read by every node (`ros2 run pcac_ros <node> --ros-args --params-file
# config/frequency_jump_ts0.25.yaml`) and by `pcac-ros sim|run`.
# Parameters under /** are shared; node sections hold that node's parameters only.
/**:
  ros__parameters:
    controller: pcac
    sample_interval: 0.25
    duration: 500.0
    score_window: 100.0
    natural_frequency: 6.283185307179586   # w_n = 2 pi rad/s (51)
    damping_ratio: 0.01                    # zeta (51)
    substeps: 0                            # 0: N = max(10, ceil(T_s / 0.005 s))
    clock_mode: lockstep
plant_sim:
  ros__parameters:
    input_timeout: 10.0
disturbance:
  ros__parameters:
    # frequency: omitted -> the plant's peak-amplification frequency w_p = w_n sqrt(1 - 2 zeta^2)
    amplitude: 1.0
    phase: 0.0
    change_time: 200.0
    change_frequency: 5.02604556578384     # 0.8 w_p
lqg_controller:
  ros__parameters:
    internal_model: true                   # designed for the old frequency w_p
    model_frequency_factor: 1.0
pcac_controller:
  ros__parameters:
    model_order: 20                        # n_hat
    horizon: 50                            # ell
    output_weight: 1000.0                  # Q = 1000 I
    move_weight: 1.0e-04                   # R
    u_max: 10.0                            # U_max = -U_min
    du_max: 5.0                            # Delta U_max = -Delta U_min
    p0: 1.0                                # P_0 = I
    theta0: 1.0e-10                        # uninformative model
    forgetting_eta: 0.1                    # eta
    tau_n: 40
    tau_d: 200
    significance: 0.001                    # alpha_F
# recorder: give the output file on the command line: -p bag_path:=bags/run.mcap
