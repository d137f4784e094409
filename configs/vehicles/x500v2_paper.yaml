# The paper's vehicle: Holybro x500 v2 (Morales-Cuadrado et al., ACC 2024), with the
# authors' measured throttle/force fit.  Only mass, size and the thrust fit are
# measured (PX4_MAVLINK.md (project notes) "Reference airframes"); everything else
# is borrowed from the Gazebo x500 (configs/vehicles/x500.yaml), the simulated model
# of the same 500 mm frame, and says so below.
name: x500v2_paper
mass_kg: 1.69                     # paper: 1.69 kg
# NOT MEASURED: the gz x500 base_link inertia (0.0216667, 0.0216667, 0.04) scaled by the
# mass ratio 1.69 / 2.064 (same frame, same mass distribution assumed).
inertia_kgm2: [0.01774, 0.01774, 0.03275]
# paper: 0.5 m motor-to-motor diagonal, quad-X: 0.25 m arm, 0.25 / sqrt(2) = 0.17678 m
# along each body axis.
rotor_px_m: [0.17678, -0.17678, 0.17678, -0.17678]
rotor_py_m: [0.17678, -0.17678, -0.17678, 0.17678]
# NOT MEASURED: the gz x500 momentConstant 0.016; PX4 quad-X spin directions
# (rotors 0, 1 CCW).
rotor_km: [0.016, 0.016, -0.016, -0.016]
# paper's fit u = 0.00705385 F + 0.0807474 sqrt(F) + 0.0252576 (collective F, N).
thrust_model: {name: x500v2_paper}
# NOT MEASURED: the gz x500 motor time constants.
motor_tau_up_s: 0.0125
motor_tau_down_s: 0.025
# NOT MEASURED: the gz x500 rotor drag linearized at its hover (0.248 N/(m/s), x and y).
drag_linear_n_per_mps: [0.248, 0.248, 0.0]
drag_quadratic_n_per_mps2: [0.0, 0.0, 0.0]
angular_drag_nm_per_radps: 0.0
