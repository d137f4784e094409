name: mode_rejected
description: PX4 refuses the switch to OFFBOARD (TEMPORARILY_REJECTED) for the first 30 s.
expects: the companion reports the refusal and exits without arming.
outcome: preflight_mode_rejected
events:
  - {t_s: 0.0, kind: reject_mode, result: TEMPORARILY_REJECTED, duration_s: 30.0}
