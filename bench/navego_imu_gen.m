% Time NaveGo's gyro_gen + acc_gen for a static record (driver for
% bench_imu_generation.py; NaveGo itself is not part of this repository).
% Usage: octave --no-gui -q navego_imu_gen.m NAVEGO_DIR SECONDS RATE
% Prints one line: "navego_seconds <elapsed tic/toc> samples <N>".
args = argv();
navego = args{1}; T = str2double(args{2}); freq = str2double(args{3});
addpath(genpath(navego));
N = round(T * freq); dt = 1 / freq;
% static, level, at rest: the generator's true inputs are given directly
ref.t = (0:N-1)' * dt;   ref.freq = freq;
ref.wb = zeros(N, 3);    ref.fb = zeros(N, 3);
ref.DCMnb_m = repmat(reshape(eye(3), 1, 9), N, 1);
ref.lat = -deg2rad(32.89) * ones(N, 1);  ref.h = 700 * ones(N, 1);
ref.vel = zeros(N, 3);
% 3DM-GX1 figures as in balancin_imu/sensors.yaml (SI), plus the RRW and
% the same per-sample white std sigma = N / sqrt(dt)
imu.g_std  = 0.0010181087 / sqrt(dt) * [1 1 1];
imu.gb_sta = 0.0122173048 * [1 1 1];
imu.gb_dyn = 3.4906585e-4 * [1 1 1];   imu.gb_corr = 100 * [1 1 1];
imu.arrw   = 1e-5 * [1 1 1];
imu.a_std  = 0.0066666667 / sqrt(dt) * [1 1 1];
imu.ab_sta = 0.0980665 * [1 1 1];
imu.ab_dyn = 0.00196133 * [1 1 1];     imu.ab_corr = 100 * [1 1 1];
imu.vrrw   = 1e-4 * [1 1 1];
randn('seed', 1); rand('seed', 1);
tic;
wb = gyro_gen(ref, imu);
fb = acc_gen(ref, imu);
el = toc;
printf('navego_seconds %.6f samples %d\n', el, N);
