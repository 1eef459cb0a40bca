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
