"""balancin_analysis: the offline batch pipeline, Monte Carlo and the Q/R map (no ROS)."""
