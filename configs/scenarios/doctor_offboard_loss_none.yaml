# Tests: nrd doctor / nrd fly's preflight read COM_OBL_RC_ACT and COM_OF_LOSS_T (nrd.doctor.checks).
name: doctor_offboard_loss_none
description: >
  PX4's offboard-loss failsafe does not bring the vehicle down - COM_OBL_RC_ACT 5 (Hold: it keeps hovering
  with nobody in control) after COM_OF_LOSS_T 5 s of holding nrd's last body-rate setpoint.
expects: nrd doctor fails offboard-loss-action and offboard-loss-timeout; nrd fly refuses before arming.
outcome: preflight_refused
px4:
  com_obl_rc_act: 5
  com_of_loss_t: 5.0
