# crane_sc node parameters. Load with: --ros-args --params-file config/crane_sc.yaml
# Every value states its SI unit; the parameter descriptions (ros2 param describe) say the same.
# Float parameters need float literals (100.0, not 100): rclpy refuses a type change.
# A node-name section wins over /** and over `-p name:=value` (use -p node_name:name:=value to override).

/**:
  ros__parameters:
    rate_hz: 100.0                 # Hz, control / reference rate; dt = 1/rate_hz = 10 ms (Sect. 6)
    diagnostics:
      period: 1.0                  # s, /diagnostics publishing period (steady clock)
    crane:                         # Table 1
      tau_s: 0.03                  # s, trolley actuator time constant (Eq. 3)
      tau_l: 0.02                  # s, winch actuator time constant (Eq. 4)
      g: 9.80665                   # m/s^2
      load_mass: 12.9              # kg
    limits:                        # Table 2; the rail is widened to [0, 20] m so that the paper's
      s_min: 0.0                   # m      trajectories 1 and 2 (trolley at s in [11, 15] m) are admissible
      s_max: 20.0                  # m
      l_min: 3.0                   # m, rope length
      l_max: 12.0                  # m
      phi_max: 0.2                 # rad, |swing angle|
      dphi_max: 0.25               # rad/s
      ds_max: 3.0                  # m/s, |trolley velocity|
      dl_max: 2.0                  # m/s, |rope velocity|
      accel_s_max: 3.0             # m/s^2
      accel_l_max: 3.0             # m/s^2
      min_rope_force: 0.0          # N, the paper demands F_S > 0

trajectory_generator:
  ros__parameters:
    initial_load:                  # rest position until the first goal (paper trajectory 1 start)
      x: 15.0                      # m
      z: 4.0                       # m, z points down
    planning:
      mode: min_time               # min_time | mean_speed
      mean_speed: 0.3              # m/s (mean_speed mode)
      tf_min: 0.5                  # s
      tf_max: 120.0                # s
      time_margin: 1.1             # factor on the shortest feasible transition time
      check_dt: 0.05               # s, sampling of the min-time search (final check on dt)
      lead_time: 0.3               # s, a re-plan while moving starts this far ahead
      start_tolerance: 0.001       # m
    topics:
      reference: /crane/reference
      goal: /crane/goal
      trajectory_request: /crane/trajectory_request
      plan_status: /crane/plan_status
      diagnostics: /diagnostics

sc_feedforward:
  ros__parameters:
    formulation: gc3               # gc3 | rc3 (gc5 / rc5 for experiments only)
    newton_max: 1                  # 1 = linear implicit Euler, the paper's real-time scheme
    tol: 1.0e-9                    # Newton tolerance on ||F||_max (Eq. 35)
    stamp_tolerance: 1.0e-6        # s, reference stamps lie on an exact dt grid
    reference_timeout: 0.05        # s without a reference -> stale in /diagnostics
    topics:
      reference: /crane/reference
      feedforward: /crane/feedforward
      diagnostics: /diagnostics
