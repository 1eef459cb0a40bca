# PX4's SIH quadrotor (make px4_sitl sihsim_quadx): src/modules/simulation/simulator_sih
# sih_params.c defaults SIH_MASS, SIH_IXX/IYY/IZZ, SIH_T_MAX, SIH_Q_MAX, SIH_L_ROLL/PITCH,
# SIH_KDV, SIH_KDW, SIH_T_TAU. SIH_L_ROLL = SIH_L_PITCH = 0.2 m are the moment arms about x and y,
# so the rotors sit at (+-0.2, +-0.2) m.
name: px4_sih
source: PX4 simulator_sih sih_params.c defaults
frame: x
mass: 1.0
ixx: 0.025
iyy: 0.025
izz: 0.030
rotors:
  - {x: 0.2, y: -0.2, spin: 1}
  - {x: -0.2, y: 0.2, spin: 1}
  - {x: 0.2, y: 0.2, spin: -1}
  - {x: -0.2, y: -0.2, spin: -1}
thrust:
  kind: linear
  thrust_max: 5.0
# SIH_Q_MAX / SIH_T_MAX = 0.1 N m / 5.0 N
moment_constant: 0.02
rotor_inertia: 0.0
motor_tau_up: 0.05
motor_tau_down: 0.05
linear_drag: 1.0
angular_damping: 0.025
# PX4's rate controller on SIH (MC_ROLLRATE_P 0.15, I 0.2, D 0.003, SIH_T_TAU 0.05) answers a
# body-rate setpoint like a second-order loop of 17-19 rad/s, damping 0.63-0.65 (fitted to
# vehicle_rates_setpoint -> vehicle_angular_velocity in two SITL ULogs): first-order time
# constant 2 * damping / frequency = 0.075 s.
rate_loop_time_constant: 0.075
# PX4 SITL's SIH quadrotor flies PX4's default attitude and rate gains (read from the firmware;
# they are the pid baseline's defaults, offboard/control/pid.py), so the mock vehicle flies those
# too, not gains derived from the motors.
autopilot_gains: px4
# PX4 EKF2's output on SIH (what ODOMETRY reports) against SIH's ground truth (PX4 SIH at 2x), by
# tools/measure_px4_estimator.py: medians over 5 ULogs (hover, figure8 and circle, attitude and
# rates setpoints, backstepping and feedback linearization); each bias a Gauss-Markov process
# whose drift 2 sigma^2 / T is fitted to the structure function of the error's slow part (below
# 2 rad/s) and whose std is the one flown (the position biases share the T that keeps both,
# xy and z; the velocity's and the attitude's std is their rms over the flights); the white
# noise from the sample-to-sample changes (EKF2's position error is smooth: ~0.1 mm of it is
# white), the position bias's smoothing from how fast the error moves (7-13 cm/s).
estimator:
  source: "tools/measure_px4_estimator.py on 5 PX4 SITL SIH ULogs (vehicle_local_position vs vehicle_local_position_groundtruth, vehicle_attitude vs vehicle_attitude_groundtruth), medians"
  output_rate_hz: 125
  delay: 0.0
  position_noise_xy: 8.85e-05
  position_noise_z: 5.32e-05
  position_bias_xy: 0.122
  position_bias_z: 0.176
  bias_time_constant: 5.36
  position_smoothing_xy: 0.329
  position_smoothing_z: 0.682
  velocity_noise: 0.00335
  velocity_bias: 0.205
  velocity_bias_time_constant: 5.35
  attitude_noise: 0.000129
  attitude_bias: 0.019
  attitude_bias_time_constant: 78.9
  heading_noise: 3.67e-05
  heading_bias: 0.0421
  rate_noise: 0.0552
  rest_noise_scale: 0.2
