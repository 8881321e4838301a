"""Tilt and gyro-bias Kalman filter (and complementary filter) for the seesaw, publishing REP-145
orientation, estimate, bias and diagnostics.
"""
