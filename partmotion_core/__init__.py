"""PartMotion core library (ROS-free)."""
