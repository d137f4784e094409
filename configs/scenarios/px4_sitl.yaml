name: px4_sitl
description: >
  PX4 SITL with SIH as it really runs (the prebuilt firmware of ../shared/px4-sitl, the PX4
  recording's firmware): (1) SIH's lockstep scheduler lets PX4's time, its physics and its stamps
  advance at 0.99x the companion's wall clock (the recording: 0.990-0.992, median 0.991,
  tests/conformance; nrd's flights on it: 0.987-0.99), so TIMESYNC's offset drifts ~9 ms per second;
  (2) EKF2 on SIH's simulated GPS reports a slowly wandering position and velocity, measured on
  real PX4 SITL as vehicle_local_position minus SIH's vehicle_local_position_groundtruth in PX4's
  own .ulg over 25 s of tracking: position 2.3-2.4 cm (x, y) and 1.4 cm (z) 1-sigma with 2-4 s
  correlation; velocity 1.8-2.3 cm/s (x, y) and 0.7 cm/s (z) with 1-2 s (sitl_mock/estimator.py,
  "drift"). The nominal scenario is a flight controller's ideal (clock 1.0, truth-valued estimate);
  this one is what `nrd bench px4` compares real PX4 SITL with.
expects: a correct companion flies its mission, lands and disarms.
outcome: mission_complete
clock_rate: 0.991
estimator:
  # velocity error: Gauss-Markov, 1.5 s; position error its leaky integral, 1.73 s:
  # std(e_p) = std(e_v) / sqrt(b (a + b)) = 1.18 std(e_v) -> 2.4 cm (x, y) from 2.0 cm/s; z 1.1 cm from 0.9 cm/s
  drift_vel_std_mps: [0.020, 0.020, 0.009]
  drift_vel_tau_s: 1.5
  drift_pos_tau_s: 1.73
