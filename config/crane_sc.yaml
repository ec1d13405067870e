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
    driver:
      command_timeout: 0.1         # s, the driver's command watchdog (crane_sim's; a real driver must have one)
    network:                       # DDS's watch of the peer on the command and measurement topics
      deadline: 0.05               # s, the longest normal gap between two samples (docs/deployment.md)
      lease: 0.3                   # s, liveliness: a peer not heard of for this long is lost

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
      state_estimate: /crane/state_estimate
      limits: /crane/limits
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

feedback_controller:
  ros__parameters:
    mode: lqr                      # sc (u = u_d) | lqr (SC+LQR, Eq. 37-39) | smc (Eq. 40-49); only while stopped
    autostart: false               # true: track as soon as the inputs are fresh and consistent (the bringup sets it)
    hold_when_stopped: true        # keep publishing zero commands while stopped
    stop:
      damp_swing: true             # after a stop ramp, hold rest where the drives stopped and damp the swing
      swing_aware: true            # stop a moving crane along a planned stop trajectory (false: velocity ramp)
    damp:                          # the damping LQR of the damped hold and ~/damp (Eq. 37, own weights)
      q_diag: [30.0, 1000.0, 30000.0, 30.0, 1000.0, 3000.0]   # on [s, l, phi, s', l', phi'] errors (SI)
      r_diag: [100.0, 100.0]       # on [u_s, u_l] (m/s)
    supervision:                   # a moving crane stops when
      max_tracking_error: 0.25     # m: the estimated load is this far from its desired position
      max_saturation_time: 0.5     # s: the tracking command stayed saturated this long
    input_timeout: 0.1             # s (node clock), older estimate / feedforward -> tracking stops
    stamp_tolerance: 1.0e-6        # s, matching window of the feedforward (t - dt - tol, t + tol]
    stamp_future_tolerance: 0.05   # s, inputs stamped later than clock + this are dropped
    enable:                        # tracking starts only this close to the desired state
      max_position_error: 0.05     # m, s and l
      max_angle_error: 0.05        # rad, phi
      max_velocity_error: 0.05     # m/s, s' and l'
      max_swing_rate_error: 0.1    # rad/s, phi'
    lqr:                           # Eq. 37; gains scheduled on the desired rope length
      weights: table3              # table3: q_diag, r_diag (the paper's) | deviations: Bryson's rule (deviation.*)
      q_diag: [1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]   # on [s, l, phi, s', l', phi'] errors (SI)
      r_diag: [100.0, 100.0]       # on [u_s, u_l] (m/s)
      deviation:                   # allowed deviations (weights: deviations; config/industrial_crane.yaml uses them)
        position: [0.01, 0.01]     # m, s and l
        speed: [0.1, 0.1]          # m/s, s' and l'
        sway: 0.01                 # m, the load's sideways offset (phi = sway / l)
        sway_speed: 0.02           # m/s
        correction: [0.1, 0.1]     # m/s, feedback on u_s, u_l
      grid_step: 0.1               # m, rope-length spacing of the precomputed gains
    smc:                           # Eq. 40-42, Table 3 (2x2 matrices row-major)
      theta_a: [1.0, 0.0, 0.0, 1.0]
      lambda_a: [0.5, 0.0, 0.0, 0.5]   # 1/s
      theta_u: [1.5, 0.0]          # m
      lambda_u: [-5.0, 0.0]        # m/s
      kappa: [1.0, 1.0]            # m/s^2
      phi: [1.0, 0.0, 0.0, 1.0]    # m/s, boundary layer
    topics:
      feedforward: /crane/feedforward
      state_estimate: /crane/state_estimate
      commands: /velocity_controller/commands
      limits: /crane/limits
      diagnostics: /diagnostics

swing_estimator:
  ros__parameters:
    use_velocity: false            # also fuse s', l' of /joint_states
    swing_sensor: false            # fuse joint swing of /joint_states (a rope-angle sensor; crane_sim swing_sensor)
    disturbance:                   # the wind's force on the load, estimated with the swing sensor only
      lean_std: 0.02               # rad, the lean the wind can cause (3 N on 12.9 kg: 0.024 rad)
      time_constant: 20.0          # s, correlation time of the estimated force
    process_noise:                 # std of white accelerations (UKF process noise; crane_estimator/ukf.py)
      drive_accel_s: 0.005         # m/s^2, trolley besides the drive model (small: no phantom swing)
      drive_accel_l: 0.005         # m/s^2, hoist
      load_accel: 0.01             # m/s^2 on the load (swing: / l); small: trust the swing model near rest
      mass_rate: 0.002             # 1/sqrt(s), random walk of the estimated mass / crane.load_mass
      mass_std: 0.05               # initial std of that ratio (crane.load_mass within about 5 %)
      tau_rate: 0.01               # 1/sqrt(s): track the drives' time constants on line (0: crane.tau_s, tau_l)
      tau_std: 0.3                 # initial std of their ratio to crane.tau_s, tau_l
    measurement_noise:             # std of the sensors (the simulated laboratory crane: closed_loop.LAB_NOISE)
      s: 0.0005                    # m
      l: 0.0005                    # m
      rope_force_relative: 0.008   # fraction of the load's weight m g (1 N at 12.9 kg)
      ds: 0.002                    # m/s
      dl: 0.002                    # m/s
    load:                          # weighing at rest (crane_estimator/weighing.py)
      weigh: true                  # weigh the load at rest, use the weighed mass in the swing model
      rated_mass: 0.0              # kg, the crane's rated load; 0: no rating (no overload check)
      overload: 1.1                # x rated_mass: an overload (swing unverified, the controller does not move it)
      min_mass: 0.0                # kg, below: no load on the hook
    initial:
      at_rest: true                # the load hangs still at the first measurement (phi = 0, tight std)
      swing_std: 0.05              # rad, phi std when the swing is unknown (and after a re-initialisation)
      swing_rate_std: 0.05         # rad/s
    stamp_tolerance: 0.001         # s, joint-state gaps must be n dt within this
    rope_force_tolerance: 0.002    # s, rope force fused if its stamp is this close to the joint-state stamp
    future_tolerance: 0.05         # s, stamps later than clock + this are dropped
    max_gap: 0.5                   # s, longer gaps re-initialise the filter (shorter: n predicts)
    resync_time: 0.1               # s with only off-grid / backward stamps before re-initialising
    predict_missing: 5             # late or lost /joint_states: predicted estimates published in a row (real time)
    deadline_grace: 0.005          # s after dt at which the next /joint_states counts as late
    gate_sigma: 6.0                # s, l further than this many innovation sigma are not fused (outliers) ...
    gate_floor: 0.02               # m ... nor closer than this (model mismatch leaves millimetres)
    outlier_limit: 10              # outliers in a row -> re-initialise (swing unknown)
    rope_force_margin: 0.2         # plausible rope force: Eq. 7 within the limits, +- this x m g and 6 sigma
    rope_force_fault_time: 0.5     # s without a plausible rope force -> load-cell fault (swing unverified)
    joint_states_timeout: 0.05     # s -> stale in /diagnostics
    rope_force_timeout: 0.05       # s -> stale in /diagnostics
    topics:
      joint_states: /joint_states
      rope_force: /rope_force
      commands: /velocity_controller/commands
      state_estimate: /crane/state_estimate
      load_estimate: /crane/load_estimate
      limits: /crane/limits
      diagnostics: /diagnostics

crane_sim:
  ros__parameters:
    plant:                         # the true crane; 0 = the shared crane.* value (set one for a model mismatch)
      tau_s: 0.0                   # s
      tau_l: 0.0                   # s
      g: 0.0                       # m/s^2
      load_mass: 0.0               # kg
      substeps: 10                 # RK4 steps per period
    # initial_load.{x, z} default to the trajectory generator's start (paper trajectory 1, 15 m / 4 m)
    initial:
      trolley_error: 0.0           # m, s0 = initial_load.x + this (paper trajectory 2: 0.5)
      phi: 0.0                     # rad, initial swing angle
      dphi: 0.0                    # rad/s
    sensor_noise: true             # add the sensors' noise and quantisation (false: ideal sensors)
    sensors:                       # the simulated laboratory crane's (closed_loop.LAB_SENSORS)
      s: 0.0005                    # m, trolley encoder noise (std)
      l: 0.0005                    # m, rope-length encoder
      ds: 0.002                    # m/s
      dl: 0.002                    # m/s
      rope_force: 1.0              # N, load cell
      s_resolution: 0.0001         # m
      l_resolution: 0.0001         # m
      rope_force_resolution: 0.1   # N
    noise_seed: 0
    wind:                          # wind on the load (crane_sim/wind.py); switch it at run time with wind.enabled
      enabled: false
      mean: 0.0                    # m/s along +x
      turbulence: 0.0              # Dryden intensity: std / mean speed (e.g. 0.15)
      length_scale: 50.0           # m, Dryden length scale
      drag_area: 0.05              # m^2, c_d A of the lab load (10 m/s: 3 N, 1.4 deg of lean at 12.9 kg)
      air_density: 1.225           # kg/m^3
      seed: 0
    gust:                          # horizontal force on the load; ~/apply_gust (std_srvs/Trigger) starts one now
      start: -1.0                  # s after the start of a scheduled gust; < 0: none
      duration: 1.0                # s
      amplitude: 0.0               # N, + along +x
    max_catch_up: 10               # real-time mode: periods one late tick may step
    sim_time:
      publish_clock: false         # true: clock source, lockstep with the commands (others: use_sim_time:=true)
      start: 1.0                   # s, first /clock value (> 0; rounded up to a multiple of dt)
      command_timeout: 0.5         # s wall to wait for a command before stepping anyway (missed step)
      real_time_factor: 0.0        # 0: as fast as the graph answers; else at most this speed
      wait_for_graph: true         # wait for a /joint_states subscriber and a command publisher first
    topics:
      commands: /velocity_controller/commands
      joint_states: /joint_states
      rope_force: /rope_force
      true_state: /crane_sim/true_state
      clock: /clock
      limits: /crane/limits
      diagnostics: /diagnostics
