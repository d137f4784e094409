# Tests: nrd doctor with a motion-capture config (pose.source natnet, relay on) against a PX4 that does not
# fuse vision.  EKF2_HGT_REF 3 is set so sitl_mock's lab set-up (lab_vision_params) keeps EKF2_EV_CTRL 0.
name: doctor_no_vision
description: PX4's EKF2_EV_CTRL is 0 (its default on main), so the vision nrd relays is not fused.
expects: nrd doctor fails ekf2-ev-ctrl when the config relays motion capture; passes "not used" without mocap.
outcome: preflight_refused
px4:
  ekf2_ev_ctrl: 0
  ekf2_hgt_ref: 3
