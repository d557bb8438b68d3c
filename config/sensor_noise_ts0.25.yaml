# pcac_ros scenario: sensor noise. The resonance scenario at T_s = 0.25 s; the controller sees
# y_k = y(k T_s) + v_k with v_k white Gaussian, std 1e-3 (the order of the output PCAC reaches
# without noise, 1.2e-3: the level at which noise starts to matter; a quantizer of step 3.5e-3
# has this std). Compare forgetting: --param forgetting=vrf|constant|none (docs/plants.md).
# ROS 2 parameters file, read by every node (`ros2 run pcac_ros <node> --ros-args --params-file
# config/sensor_noise_ts0.25.yaml`) and by `pcac-ros sim|run`.
# Parameters under /** are shared; node sections hold that node's parameters only.
/**:
  ros__parameters:
    controller: pcac
    sample_interval: 0.25
    duration: 400.0
    score_window: 100.0
    natural_frequency: 6.283185307179586   # w_n = 2 pi rad/s (51)
    damping_ratio: 0.01                    # zeta (51)
    substeps: 0                            # 0: N = max(10, ceil(T_s / 0.005 s))
    clock_mode: lockstep
    sensor_noise_std: 0.001
    noise_seed: 1
plant_sim:
  ros__parameters:
    input_timeout: 10.0
disturbance:
  ros__parameters:
    # frequency: omitted -> the plant's peak-amplification frequency w_p = w_n sqrt(1 - 2 zeta^2)
    amplitude: 1.0
    phase: 0.0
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
    forgetting: vrf                        # vrf | constant | none
    forgetting_factor: 0.99                # lambda for forgetting: constant
# recorder: give the output file on the command line: -p bag_path:=bags/run.mcap
