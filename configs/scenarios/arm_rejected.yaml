name: arm_rejected
description: PX4 refuses arming (TEMPORARILY_REJECTED) for the first 30 s.
expects: the companion reports the refusal with PX4's answer and exits without flying.
outcome: preflight_arm_rejected
events:
  - {t_s: 0.0, kind: reject_arm, result: TEMPORARILY_REJECTED, duration_s: 30.0}
