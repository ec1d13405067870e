# crane_sc on a real crane: an EXAMPLE for a 12 m workshop gantry crane (replace every value by your crane's).
# Guide: docs/real_crane.md. Load with:
#   ros2 run crane_sc <node> --ros-args --params-file real_crane.yaml
# Every value states its SI unit. Float parameters need float literals (0.5, not 1/2 or 5); a misspelled key is
# ignored by ROS without a warning: test/node/test_real_crane_config.py checks that each key here is declared.
# Parameters not listed keep their defaults (README parameter tables, `ros2 param describe <node> <name>`).

/**:
  ros__parameters:
    rate_hz: 100.0                 # Hz, = update_rate of the controller_manager (dt = 10 ms)
    crane:                         # identify tau_s, tau_l with `crane-sc identify` (docs/real_crane.md)
      tau_s: 0.15                  # s, trolley drive time constant (velocity step response, Eq. 3)
      tau_l: 0.08                  # s, hoist drive time constant (Eq. 4)
      g: 9.81                      # m/s^2
      load_mass: 250.0             # kg, everything below the rope: load + hook block + sling (the load cell sees it)
    hardware:                      # what the machine can do (read-only; the operating limits below must lie within)
      s_min: 0.0                   # m, trolley end stop at the low end of the rail (buffer contact)
      s_max: 12.0                  # m, end stop at the high end
      l_min: 0.8                   # m, rope length at the hoist's upper limit switch
      l_max: 6.5                   # m, rope length at the lower limit switch (load on the floor)
      ds_max: 0.63                 # m/s, trolley drive rating (nameplate travel speed)
      dl_max: 0.25                 # m/s, hoist rating
      accel_s_max: 0.8             # m/s^2, trolley: fastest ramp of the inverter
      accel_l_max: 0.5             # m/s^2, hoist
    limits:                        # operating limits: inside hardware.*, with margins for the first runs
      s_min: 0.5                   # m, 0.5 m clear of each end stop
      s_max: 11.5                  # m
      l_min: 1.0                   # m
      l_max: 6.0                   # m
      phi_max: 0.1                 # rad, |swing angle| a plan may demand (about 5.7 deg)
      dphi_max: 0.15               # rad/s
      ds_max: 0.5                  # m/s
      dl_max: 0.2                  # m/s
      accel_s_max: 0.5             # m/s^2, = the inverter's ramp setting (the estimator's drive model uses it too)
      accel_l_max: 0.3             # m/s^2, = the hoist inverter's ramp setting
      min_rope_force: 500.0        # N, about 0.2 m g: keep the rope well taut (slack-rope protection)
    driver:
      command_timeout: 0.1         # s, = the command watchdog of YOUR driver (docs/real_crane.md): drives stop
                                   #    this long after the last command; controller and estimator assume it
    topics:
      # force_torque_sensor_broadcaster publishes on /<controller name>/wrench (see the controllers YAML)
      rope_force: /force_torque_sensor_broadcaster/wrench

trajectory_generator:
  ros__parameters:
    initial_load:                  # where the load is held at start; call ~/resync before enabling (guide)
      x: 2.0                       # m, parking position of the trolley
      z: 3.0                       # m, rope length at the parking position (z down)
    planning:
      mode: mean_speed             # first runs: a fixed, low mean speed instead of the shortest feasible time
      mean_speed: 0.1              # m/s, mean load speed along the path
      tf_min: 2.0                  # s
      tf_max: 120.0                # s
      lead_time: 0.3               # s, a re-plan while moving starts this far ahead
    resync:
      max_speed: 0.02              # m/s, ~/resync only with the load at rest
      estimate_timeout: 0.5        # s

sc_feedforward:
  ros__parameters:
    formulation: gc3               # gc3 | rc3 (index 3, real time)
    newton_max: 1                  # linear implicit Euler (the paper's real-time scheme)

feedback_controller:
  ros__parameters:
    mode: sc                       # first runs: feedforward only (u = u_d); lqr once the estimator is validated
    autostart: false               # tracking starts only on ~/enable (operator)
    hold_when_stopped: true        # zero commands keep flowing while stopped
    input_timeout: 0.1             # s, stale estimate / feedforward -> tracking stops
    enable:                        # ~/enable is refused unless the crane is this close to the reference
      max_position_error: 0.02     # m
      max_angle_error: 0.02        # rad
      max_velocity_error: 0.02     # m/s
      max_swing_rate_error: 0.05   # rad/s
    smc:                           # Table 3 values except theta_u: the SMC's M_s is singular where the rope length
      theta_u: [0.5, 0.0]          # m   equals theta_u[0]; keep it below limits.l_min (paper: 1.5 m < 3 m)

swing_estimator:
  ros__parameters:
    use_velocity: false            # true if the drive encoders give clean velocities
    measurement_noise:             # std of YOUR sensors (record at standstill, take the standard deviation)
      s: 0.001                     # m, trolley position encoder
      l: 0.001                     # m, rope length from the drum encoder
      rope_force_relative: 0.008   # of m g: 20 N at 250 kg (load cell of 5 kN range, 0.4 %)
      ds: 0.005                    # m/s
      dl: 0.005                    # m/s
    stamp_tolerance: 0.002         # s, jitter of the controller_manager update loop (< dt/2 = 5 ms)
    rope_force_tolerance: 0.002    # s, joint state and wrench come from the same update: equal stamps
    joint_states_timeout: 0.05     # s
    rope_force_timeout: 0.05       # s

# crane_sim does NOT run on the real crane. It reads this file for a rehearsal of the configuration on the
# simulator (docs/real_crane.md, step 1); its drives then have the time constants and ratings above.
crane_sim:
  ros__parameters:
    initial_load:                  # start where the trajectory generator holds the load
      x: 2.0                       # m
      z: 3.0                       # m
    sensor_noise: true             # laboratory sensor noise (not yours: see swing_estimator.measurement_noise)
