"""ROS 2 adapters of crane_sc: one module per node plus the shared infrastructure.

Infrastructure (reused by every node):
    qos          - crane_sc.interfaces QoS intents -> rclpy QoSProfile
    peers        - DDS's watch of the peer on the command and measurement topics (deadline, liveliness)
    parameters   - declaration from one spec table per node, ranges, cross-field and run-time validation
    diagnostics  - preallocated timing statistics and counters, published on /diagnostics at 1 Hz
    conversions  - message <-> array conversions, validated (NaN/inf, sizes, joint names -> ValueError)
    runner       - ``run_node``: init, signals, single-threaded spin, orderly shutdown with a hard deadline
ROS-free logic (plain classes, tested without rclpy):
    reference_planner    - the generator's plan queue, goal/request planning (min-time, feasibility)
    feedforward_stream   - the servo-constraint solver driven by the reference stream (reset/step/recovery)
    feedforward_matching - which feedforward sample serves a state estimate (stamps, offset grids, gaps)
    feedback_supervisor  - enable / stop / watchdog state machine around the FeedbackLaw
Nodes (crane_estimator.node and crane_sim.node are the other two):
    trajectory_generator - /crane/goal, /crane/trajectory_request -> /crane/reference at rate_hz; ~/resync
    sc_feedforward       - /crane/reference -> /crane/feedforward (GC3/RC3, Sect. 3-4)
    feedback_controller  - /crane/feedforward + /crane/state_estimate -> /velocity_controller/commands
"""
