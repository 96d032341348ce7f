"""ROS 2 over rmw_zenoh: the wire format, the `swarm ros2` bridge (the `[ros2]` extra, rosbags)."""
