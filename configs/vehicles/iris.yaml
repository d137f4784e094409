# Gazebo-classic iris, as flown by PX4 SITL `make px4_sitl gazebo-classic_iris`.
# Source: PX4-SITL_gazebo-classic models/iris/iris.sdf.jinja (links, inertia, rotor
# joint poses, gazebo_motor_model parameters); PX4_MAVLINK.md (project notes).
name: iris
# base_link 1.5 kg + /imu_link 0.015 kg + 4 rotors x 0.005 kg = 1.535 kg (the notes'
# value; recent iris.sdf.jinja also carries a 0.01 kg gps0 link: 1.545 kg).
mass_kg: 1.535
# base_link inertia (ixx = iyy = 0.029125, izz = 0.055225); the small rotor/imu links
# are not added (they would add ~0.0009 on Ixx/Iyy from the rotor point masses).
inertia_kgm2: [0.029125, 0.029125, 0.055225]
# rotor_i_joint poses in the sdf are FLU: rotor_0 (0.13, -0.22), rotor_1 (-0.13, 0.20),
# rotor_2 (0.13, 0.22), rotor_3 (-0.13, -0.20) m; FRD flips y.  The arms are not
# symmetric front/back (0.22 m vs 0.20 m lateral), as in the sdf.
rotor_px_m: [0.13, -0.13, 0.13, -0.13]
rotor_py_m: [0.22, -0.20, -0.22, 0.20]
# momentConstant 0.06 (PX4's iris airframe uses CA_ROTOR*_KM 0.05 for its allocator);
# turningDirection ccw for rotors 0 (front_right) and 1 (back_left), cw for 2 and 3.
rotor_km: [0.06, 0.06, -0.06, -0.06]
# motorConstant 5.84e-6, maxRotVelocity 1100, PX4 command w = 1000 u + 100 rad/s.
# u = 0 is armed idle (w = 100 rad/s, 0.2336 N in all).
thrust_model: {name: gazebo_iris}
# timeConstantUp 0.0125 s, timeConstantDown 0.025 s (lag on rotor speed = lag on u,
# the speed map being affine).
motor_tau_up_s: 0.0125
motor_tau_down_s: 0.025
# No body drag in the sdf.  Rotor drag -|w| * rotorDragCoefficient (1.75e-4) * v_perp,
# linearized at hover w = 802.7 rad/s: 4 * 802.7 * 1.75e-4 = 0.562 N/(m/s) on body x, y.
drag_linear_n_per_mps: [0.562, 0.562, 0.0]
drag_quadratic_n_per_mps2: [0.0, 0.0, 0.0]
angular_drag_nm_per_radps: 0.0
