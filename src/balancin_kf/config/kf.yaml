# Defaults of the balancin_kf tilt-filter node (src/balancin_kf/README.md).  Pass with
#   python -m balancin_kf.node --ros-args --params-file src/balancin_kf/config/kf.yaml
# -1 means "not set": take the value from the IMU profile (sigma_*) or the
# estimator's default (P0_*); a kind's option at 0 is derived from the noise.
# P0_* are standard deviations.
balancin_kf:
  ros__parameters:
    filter_type: bias_kalman   # a kind of balancin_kf.kinds: bias_kalman | consider |
                               # kalman | complementary | mahony (read-only)
    imu_output: mean           # mean | instantaneous  (input sample convention)
    imu_offset: 0.0            # m     IMU distance from the pivot along the bar
    profile: 3dm_gx1           # balancin_imu catalog key: Q and R defaults (read-only)
    rate: 100.0                # Hz, nominal rate of the per-sample defaults
    sigma_v: -1.0              # rad/s/sqrt(Hz)   gyro white-noise density
    sigma_u: -1.0              # rad/s^2/sqrt(Hz) gyro bias random walk
    sigma_a: -1.0              # m/s^2            per-sample accel noise std (y, z)
    measurement: atan2         # atan2 | asin
    q_form: exact              # exact | first_order
    max_gap: 0.25              # s
    gap_policy: predict        # predict | reset
    bias0: 0.0                 # rad/s initial gyro bias
    P0_theta: -1.0             # rad   initial tilt std (-1: std of the first accel tilt)
    P0_bias: -1.0              # rad/s initial bias std (-1: the profile turn-on spread, else 1 deg/s)
    gravity: 9.80665           # m/s^2
    stale_after: 0.5           # s (wall) without input before /diagnostics says stale
    report_ready: false        # launched graphs: report on /balancin/ready once matched
    wait_for_readers: ''       # "topic:count,..." readers each output needs to be ready
    lockstep: false            # --lockstep graphs: report samples taken on /balancin/lockstep
    # and each kind's own options, <kind>.<option> (0 = derived from the noise), declared
    # from its registry entry (balancin_kf/kinds.py), e.g. complementary.tau [s]:
    # `ros2 param describe /balancin_kf complementary.tau`

# A second filter run side by side: node balancin_<kind>, outputs under <kind>/.
balancin_complementary:
  ros__parameters:
    filter_type: complementary
    profile: 3dm_gx1
