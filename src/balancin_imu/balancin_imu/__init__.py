"""MEMS IMU error model (white noise, biases, Gauss-Markov instability, rate random walk, scale,
misalignment, saturation, quantisation) publishing sensor_msgs/Imu, and an Allan deviation tool.
"""
