# crane_sc's second shipped crane: a typical 5 t overhead (or gantry) trolley crane with frequency-converter drives.
# A complete node parameters file: keys it leaves out keep the nodes' defaults (README parameter tables).
#   ros2 run crane_sc <node> --ros-args --params-file industrial_crane.yaml
#   crane-sc simulate --crane industrial ...;  crane-sc compare --crane industrial;  crane_bringup --crane industrial
# Every value states its SI unit. Float parameters need float literals (0.5, not 1/2).
#
# Where the values come from (public sources; figures for this class of crane, not one machine's data sheet):
# - speeds: US Unified Facilities Guide Specification UFGS 14622N (monorail hoists): trolley high speed 250 or
#   500 mm/s, actual speeds within +-15 %; its Table 2 gives 20-125 mm/s lifting speed for 5 t hoists. Trolley
#   0.5 m/s (30 m/min), hoist 0.125 m/s (7.5 m/min) here, both at the fast end of that class.
# - accelerations: drive vendors' guidance for crane crabs keeps the acceleration below about 0.75 m/s^2 (ABB,
#   crab traversing drives); a frequency converter's ramp sets it (0.5 m/s^2: full trolley speed in 1 s).
# - drive time constants: a frequency converter's speed loop answers within a few hundred ms; 0.2 s (trolley)
#   and 0.15 s (hoist) are assumed values: identify yours with `crane-sc identify` (docs/real_crane.md).
# - load cell: crane load pins for overload protection are rated at about twice the capacity (100 kN here) with a
#   non-repeatability of +-0.25 % of full scale (Strainsert, load pins for crane sheaves); overload cut-outs trip
#   at 110 % of the rated load (ABUS, overload protection). Noise 50 N (0.05 % of full scale), 10 N resolution.
# - positions: laser distance meters on the trolley and absolute drum encoders on the hoist measure to about
#   +-1 mm (e.g. SICK DL100 class); 1 mm noise and resolution here.
# - rope 2-20 m and rail 40 m: a hall crane of 40 m span and 20 m height of lift.

/**:
  ros__parameters:
    rate_hz: 100.0                 # Hz
    crane:
      tau_s: 0.2                   # s, trolley drive time constant (frequency converter speed loop; assumed)
      tau_l: 0.15                  # s, hoist drive time constant (assumed)
      g: 9.81                      # m/s^2
      load_mass: 5000.0            # kg, rated load; the model's mass (hook block and sling included)
    hardware:                      # what the machine can do
      s_min: 0.0                   # m, trolley end stops
      s_max: 40.0                  # m
      l_min: 1.5                   # m, rope length at the upper hoist limit switch
      l_max: 20.0                  # m, at the lower limit switch
      ds_max: 0.5                  # m/s, trolley rating (30 m/min)
      dl_max: 0.125                # m/s, hoist rating (7.5 m/min)
      accel_s_max: 0.5             # m/s^2, trolley ramp
      accel_l_max: 0.3             # m/s^2, hoist ramp
    limits:                        # operating limits, inside hardware.*
      s_min: 0.5                   # m, clear of the end stops
      s_max: 39.5                  # m
      l_min: 2.0                   # m
      l_max: 20.0                  # m
      phi_max: 0.1                 # rad, |swing angle| a plan may demand (5.7 deg)
      dphi_max: 0.1                # rad/s
      ds_max: 0.5                  # m/s
      dl_max: 0.125                # m/s
      accel_s_max: 0.5             # m/s^2
      accel_l_max: 0.3             # m/s^2
      min_rope_force: 5000.0       # N, about 0.1 m g at the rated load: keep the rope taut

trajectory_generator:
  ros__parameters:
    initial_load:
      x: 10.0                      # m
      z: 10.0                      # m, z down
    planning:
      tf_max: 300.0                # s, a 39 m move at 0.5 m/s takes about 3 minutes on the degree-9 timing law

feedback_controller:
  ros__parameters:
    supervision:
      max_tracking_error: 0.5      # m
    lqr:
      weights: deviations          # Bryson's rule (the paper's Table 3 damps the swing by 0.02-0.2 on 2-20 m ropes)
      deviation:                   # allowed deviations: the same intent on every rope length
        position: [0.01, 0.01]     # m, trolley and rope length (0.05: damping 0.64, but a drive mismatch is followed less)
        speed: [0.1, 0.1]          # m/s
        sway: 0.01                 # m, the load beside the rope's rest line
        sway_speed: 0.02           # m/s
        correction: [0.1, 0.1]     # m/s, feedback on u_s, u_l
    smc:
      theta_u: [1.0, 0.0]          # m, below limits.l_min (the SMC's M_s is singular where l = theta_u[0])

swing_estimator:
  ros__parameters:
    process_noise:
      tau_rate: 0.01               # 1/sqrt(s): track the drives' time constants on line (the data sheet's are a guess)
    disturbance:                   # with a swing sensor (swing_sensor: true here and in crane_sim)
      lean_std: 0.002              # rad: 1.5 m^2 at 10 m/s lean 5 t by 0.0019 rad (a wider prior follows noise)
    measurement_noise:             # the sensors below
      s: 0.001                     # m
      l: 0.001                     # m
      rope_force_relative: 0.001   # of m g: 50 N at 5 t
      ds: 0.005                    # m/s
      dl: 0.005                    # m/s
    load:
      rated_mass: 5000.0           # kg; a weighed load above 1.1 x this is an overload (the crane does not move it)
      min_mass: 100.0              # kg, about the hook block: below, no load on the hook

crane_sim:
  ros__parameters:
    initial_load:
      x: 10.0                      # m
      z: 10.0                      # m
    wind:                          # off; crane_sim's wind.enabled switches it at run time
      drag_area: 1.5               # m^2, c_d A of a 5 t load (5 m/s: 23 N, 0.03 deg of lean)
    sensors:
      s: 0.001                     # m, laser distance meter
      l: 0.001                     # m, drum encoder
      ds: 0.005                    # m/s
      dl: 0.005                    # m/s
      rope_force: 50.0             # N, load pin of 100 kN
      s_resolution: 0.001          # m
      l_resolution: 0.001          # m
      rope_force_resolution: 10.0  # N
