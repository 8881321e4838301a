# Default parameters of the balancin_imu node (balancin_imu.node.ImuNode).
# Every parameter is read-only: set it here or with -p at start-up.
# Use: balancin_imu_node --ros-args --params-file imu.yaml
# Units are SI; src/balancin_imu/README.md has the full table.
balancin_imu:
  ros__parameters:
    profile: 3dm_gx1              # catalog profile: 3dm_gx1, adis16405, adis16488, ideal
    seed: 0                       # same seed -> bit-identical output
    rate: 100.0                   # [Hz] sensor rate; the model uses dt = 1/rate
    latency: 0.0                  # [s] added to every truth stamp (>= 0)
    frame_id: imu_link
    static_bias_mode: random_sign # random_sign | gaussian | navego
    report_ready: false           # launched graphs: report on /balancin/ready once matched
    wait_for_readers: ''          # "topic:count,..." readers each output needs to be ready
    lockstep: false               # --lockstep graphs: report samples taken on /balancin/lockstep
    enable:                       # switch each error term on/off
      white: true
      static_bias: true
      bias_instability: true
      rate_random_walk: true
      scale_factor: true
      nonlinearity: true
      misalignment: true
      saturation: true
      quantisation: true
    # Profile overrides, SI: .nan = keep the profile value, a number = all
    # three axes, [x, y, z] = per axis (e.g. corr_time: [100.0, 100.0, .inf]).
    gyro:
      noise_density: .nan         # [rad/s/sqrt(Hz)] >= 0
      static_bias: .nan           # [rad/s] >= 0
      bias_instability: .nan      # [rad/s] >= 0
      corr_time: .nan             # [s] > 0, .inf = random walk
      random_walk: .nan           # [rad/s^2/sqrt(Hz)] >= 0
      scale_factor: .nan          # [1] > -1
      nonlinearity: .nan          # [1] >= 0 (fraction of full scale)
      misalignment: .nan          # [rad] >= 0
      range: .nan                 # [rad/s] > 0, .inf = none
      bits: .nan                  # 0 (off) or 2..64
    accel:
      noise_density: .nan         # [m/s^2/sqrt(Hz)] >= 0
      static_bias: .nan           # [m/s^2] >= 0
      bias_instability: .nan      # [m/s^2] >= 0
      corr_time: .nan             # [s] > 0, .inf = random walk
      random_walk: .nan           # [m/s^3/sqrt(Hz)] >= 0
      scale_factor: .nan          # [1] > -1
      nonlinearity: .nan          # [1] >= 0
      misalignment: .nan          # [rad] >= 0
      range: .nan                 # [m/s^2] > 0, .inf = none
      bits: .nan                  # 0 (off) or 2..64
