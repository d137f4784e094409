# nrd identify's validation airframe (nrd bench identified, tests/unit/test_identify_*): the paper's x500 v2
# (configs/vehicles/x500v2_paper.yaml) with what a real vehicle hides from its config: +20 % mass (a battery
# and a camera: 2.03 kg), motors 3.2x / 2.4x slower (motor_tau_up/down 40 / 60 ms), 3x the rotor drag (0.75 N/(m/s)).
# The identifier is not told; it must recover the effect of each.
name: x500v2_perturbed
mass_kg: 2.03
inertia_kgm2: [0.01774, 0.01774, 0.03275]
rotor_px_m: [0.17678, -0.17678, 0.17678, -0.17678]
rotor_py_m: [0.17678, -0.17678, -0.17678, 0.17678]
rotor_km: [0.016, 0.016, -0.016, -0.016]
thrust_model: {name: x500v2_paper}
motor_tau_up_s: 0.04
motor_tau_down_s: 0.06
drag_linear_n_per_mps: [0.75, 0.75, 0.0]
drag_quadratic_n_per_mps2: [0.0, 0.0, 0.0]
angular_drag_nm_per_radps: 0.0
