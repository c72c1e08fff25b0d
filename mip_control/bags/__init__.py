"""rosbag2 bags: writing, reading and salvaging them (no rclpy)."""
