"""Top layer: offline pipeline, Monte Carlo and tuning tools (no ROS in the cores)."""
