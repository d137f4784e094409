# Tests: nrd doctor / nrd fly's preflight compare MPC_THR_HOVER with the config's thrust model (nrd.doctor.checks).
name: doctor_bad_hover
description: PX4's MPC_THR_HOVER is 0.75, far above the 0.47 the x500v2 thrust model needs to hover 1.69 kg.
expects: nrd doctor fails hover-throttle (beyond 0.15) and says to set MPC_THR_HOVER 0.47; nrd fly refuses.
outcome: preflight_refused
px4:
  mpc_thr_hover: 0.75
