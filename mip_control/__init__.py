"""Models, linearisation, control design and estimation for two-wheeled balancing robots (no rclpy in the maths modules)."""
