"""PartMotion ROS 2 side."""
