# Tests: nrd doctor / nrd fly's preflight read MC_ROLLRATE_MAX against nrd's rate barrier (nrd.doctor.checks).
name: doctor_tiny_rate_limit
description: PX4's roll-rate limit MC_ROLLRATE_MAX is 20 deg/s, below nrd's 0.8 rad/s (45.8 deg/s) barrier.
expects: nrd doctor fails rate-limits naming MC_ROLLRATE_MAX; nrd fly refuses before arming.
outcome: preflight_refused
px4:
  mc_rollrate_max: 20.0
