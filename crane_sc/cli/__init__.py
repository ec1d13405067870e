"""Command-line tools (offline, no ROS): ``crane-sc feedforward|reproduce|simulate``."""
