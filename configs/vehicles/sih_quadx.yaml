# PX4 SIH quadrotor X (airframe 10040_sihsim_quadx), the simulator behind
# tests/data/px4_reference.  Sources: PX4-Autopilot src/modules/simulation/
# simulator_sih/sih.cpp (generate_force_and_torques, equations_of_motion) and
# sih_params.yaml (parameter defaults; the airframe overrides none of them).
name: sih_quadx
mass_kg: 1.0                      # SIH_MASS
inertia_kgm2: [0.025, 0.025, 0.03]  # SIH_IXX, SIH_IYY, SIH_IZZ (SIH_IXY/IXZ/IYZ = 0)
# SIH computes Mx = SIH_L_ROLL * T_MAX * (-u0 + u1 + u2 - u3) and
# My = SIH_L_PITCH * T_MAX * (u0 - u1 + u2 - u3): every rotor has a roll arm and a pitch
# arm of 0.2 m, i.e. rotors at (+-0.2, +-0.2) m (0.283 m from the centre), not 0.2/sqrt2.
rotor_px_m: [0.2, -0.2, 0.2, -0.2]  # SIH_L_PITCH
rotor_py_m: [0.2, -0.2, -0.2, 0.2]  # SIH_L_ROLL
# Mz = SIH_Q_MAX * (u0 + u1 - u2 - u3), SIH_Q_MAX = 0.1 N m per rotor at full thrust
# SIH_T_MAX = 5 N: km = 0.1 / 5 = 0.02 N m/N, + for rotors 0 and 1 (CCW).
rotor_km: [0.02, 0.02, -0.02, -0.02]
# T = SIH_T_MAX * sum(u_i): 4 x 5 N, linear in u.
thrust_model: {name: linear, params: {max_force_n: 20.0}}
# SIH_T_TAU = 0.05 s, the same spinning up and down.
motor_tau_up_s: 0.05
motor_tau_down_s: 0.05
# SIH_KDV = 1.0 N/(m/s): Fa = -KDV * v_apparent (isotropic, so body axes = world axes).
drag_linear_n_per_mps: [1.0, 1.0, 1.0]
drag_quadratic_n_per_mps2: [0.0, 0.0, 0.0]
# SIH_KDW = 0.025 N m/(rad/s): Ma = -KDW * w_B.
angular_drag_nm_per_radps: 0.025
