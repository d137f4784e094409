# Gazebo (gz-sim) x500, as flown by PX4 SITL `make px4_sitl gz_x500`.
# Sources: PX4-gazebo-models models/x500_base/model.sdf (links, inertia, rotor poses)
# and models/x500/model.sdf (MulticopterMotorModel plugin parameters);
# PX4_MAVLINK.md (project notes) "Reference airframes".
name: x500
# base_link 2.0 kg + 4 rotor links x 0.016 kg (sdf: 0.016077 each, total 2.0643 kg).
mass_kg: 2.064
# base_link inertia from model.sdf (ixx = iyy = 0.0216667, izz = 0.04).  Not included:
# the rotor links' point-mass contribution (4 x 0.016 kg at r = 0.246 m, 0.06 m above
# the base), about +0.0022 on Ixx/Iyy and +0.0039 on Izz (~10 %).
inertia_kgm2: [0.02166666666666667, 0.02166666666666667, 0.04]
# Rotor poses in model.sdf are FLU (x fwd, y left): rotor_0 (0.174, -0.174), rotor_1
# (-0.174, 0.174), rotor_2 (0.174, 0.174), rotor_3 (-0.174, -0.174); FRD flips y.
# (PX4's 4001_gz_x500 airframe declares CA_ROTOR*_PX/PY 0.13/0.22 in older trees and
# 0.175/0.175 in newer ones: those feed PX4's allocator, the physics is the sdf.)
rotor_px_m: [0.174, -0.174, 0.174, -0.174]
rotor_py_m: [0.174, -0.174, -0.174, 0.174]
# momentConstant 0.016; turningDirection ccw for rotors 0, 1 and cw for 2, 3.  The gz
# motor model applies -turning_direction * f * momentConstant about the rotor axis
# (FLU z up), i.e. +0.016 f about FRD z for a ccw rotor: PX4's sign for CA_ROTORi_KM.
rotor_km: [0.016, 0.016, -0.016, -0.016]
# motorConstant 8.54858e-6 N/(rad/s)^2, maxRotVelocity 1000 rad/s, w = 1000 u.
thrust_model: {name: gazebo_x500}
# timeConstantUp / timeConstantDown of the motor plugin (a lag on rotor speed; the
# speed map is affine in u, so it is the same lag on the normalized actuator state).
motor_tau_up_s: 0.0125
motor_tau_down_s: 0.025
# The sdf has no body drag (empty velocity_decay).  Its rotor drag is
# -|w| * rotorDragCoefficient (8.06428e-5) * v_perp per rotor, v_perp the air velocity
# in the rotor plane: linearized at the hover speed w = 769.4 rad/s,
# 4 * 769.4 * 8.06428e-5 = 0.248 N/(m/s) on body x and y, none on z.
drag_linear_n_per_mps: [0.248, 0.248, 0.0]
drag_quadratic_n_per_mps2: [0.0, 0.0, 0.0]
angular_drag_nm_per_radps: 0.0
