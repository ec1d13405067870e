"""The fixtures of this layer's tests: ``ros`` (an rclpy context, executor and helpers) and ``launcher`` (processes
with a hard deadline, all gone when the test ends), from ros_harness."""
from ros_harness import launcher, ros  # noqa: F401 - fixtures
