# ros2_control controllers of a crane driven by crane_sc (EXAMPLE; docs/real_crane.md).
# Load with the controller manager:   ros2 run controller_manager ros2_control_node --ros-args --params-file this.yaml
# (robot_description with the <ros2_control> tag of docs/real_crane.md), then activate:
#   ros2 run controller_manager spawner joint_state_broadcaster velocity_controller force_torque_sensor_broadcaster
# Topics: /joint_states, /velocity_controller/commands, /force_torque_sensor_broadcaster/wrench.

controller_manager:
  ros__parameters:
    update_rate: 100               # Hz, = rate_hz of crane_sc (config/real_crane.yaml)
    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster
    velocity_controller:           # the name makes the topic /velocity_controller/commands
      type: velocity_controllers/JointGroupVelocityController
    force_torque_sensor_broadcaster:
      type: force_torque_sensor_broadcaster/ForceTorqueSensorBroadcaster

velocity_controller:
  ros__parameters:
    joints:                        # order of Float64MultiArray.data: [u_s, u_l] in m/s
      - trolley
      - hoist

force_torque_sensor_broadcaster:
  ros__parameters:
    frame_id: hook                 # required (not empty): frame of the load cell
    interface_names:               # a one-axis load cell: only force.z (rope tension in N, > 0)
      force:
        z: load_cell/force.z
