"""Analysis of runs and of the model: metrics, reports, figures, animations (no rclpy)."""
