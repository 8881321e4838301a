# Default parameters of the seesaw simulator node (balancin_sim).
# Units: SI / REP-103 (rad, rad/s, N, N m, s, Hz). Load with
#   --ros-args --params-file sim.yaml   or   balancin_launch --params sim.yaml
/**/balancin_sim:  # any namespace
  ros__parameters:
    inertia: 0.1  # moment of inertia J about the pivot [kg m^2]
    arm_length: 0.25  # pivot to rotor distance l [m]
    motor_time_constant: 0.02  # first-order rotor thrust lag (0 = instant) [s]
    thrust_min: 0.0  # lowest thrust per rotor [N]
    thrust_max: 5.0  # highest thrust per rotor (> thrust_min) [N]
    damping: 0.01  # viscous pivot friction b [N m s/rad]
    pendulum_mgd: 0.0  # m g d of the centre-of-mass offset (> 0 below the pivot) [N m]
    disturbance_std: 0.0  # white disturbance torque per physics step, std [N m]
    physics_rate: 1000.0  # fixed integration rate [Hz]
    gravity: 9.80665  # gravitational acceleration [m/s^2]
    seed: 0  # seed of every random draw of the simulator
    theta0: 0.0  # initial angle [rad]
    output_rate: 100.0  # publication rate (must divide physics_rate) [Hz]
    imu_offset: 0.0  # IMU mount distance from the pivot along +y (the bar) [m]
    frame_id: 'imu_link'  # frame of the perfect IMU
    publish_clock: true  # publish /clock with the simulation time
    clock_rate: 100.0  # most /clock messages per simulated second: every k-th output, k = ceil(output_rate / clock_rate), and the last [Hz]
    real_time_factor: 1.0  # simulated seconds per wall second (large = as fast as the CPU allows)
    duration: 0.0  # simulated seconds to run, then exit 0 (0 = until stopped) [s]
    wait_for_subscribers: 0  # start the clock only once the perfect-IMU (or JointState) ground-truth topic has this many subscribers (the launcher sets it so no chain misses the first samples)
    wait_for_readers: ''  # "topic:count,..." matched readers each output needs before the clock starts
    wait_for_nodes: ''  # comma list of node names that must report on /balancin/ready first (the launcher sets it)
    lockstep: false  # publish only within lockstep_window samples of the slowest consumer
    lockstep_skip: ''  # nodes of wait_for_nodes lockstep does not wait for (viewers)
    lockstep_window: 200  # samples ahead of the slowest consumer (< queue depth 1000)
    lockstep_timeout: 5.0  # wall seconds a consumer short of the count may stall [s]
    start_timeout: 10.0  # wall seconds to wait for those subscribers before starting anyway [s]
    start_delay: 0.5  # extra wall seconds after the subscribers appeared (rest of the graph discovers itself meanwhile) [s]
    kp: 14.0  # PID proportional gain [N m/rad]
    ki: 4.0  # PID integral gain [N m/(rad s)]
    kd: 2.0  # PID derivative gain (on the measurement) [N m s/rad]
    derivative_filter: 0.005  # derivative low-pass time constant [s]
    anti_windup: 'back_calculation'  # integrator anti-windup scheme
    base_thrust: -1.0  # thrust per rotor at zero command (-1 = mid range) [N]
    reference:
      profile: 'square'  # setpoint profile
      amplitude: 0.17453292519943295  # square/sine/chirp amplitude [rad]
      offset: 0.0  # square/sine/chirp offset [rad]
      period: 8.0  # square wave period [s]
      frequency: 0.2  # sine frequency [Hz]
      value: 0.0  # hold setpoint [rad]
      t0: 1.0  # step time [s]
      before: 0.0  # step: setpoint before t0 [rad]
      after: 0.17453292519943295  # step: setpoint after t0 [rad]
      f0: 0.1  # chirp start frequency [Hz]
      f1: 2.0  # chirp end frequency [Hz]
      sweep_duration: 20.0  # chirp sweep duration [s]
      chirp_after: 'repeat'  # chirp after the sweep
      times: [0.0]  # sequence: switch times (increasing) [s]
      values: [0.0]  # sequence: setpoints [rad]
