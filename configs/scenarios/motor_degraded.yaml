name: motor_degraded
description: Motor 0 (front right) loses 25 % of its thrust at t = 15 s.
expects: the vehicle stays controllable; tracking error grows; the companion completes or aborts on its tracking-error bound.
outcome: mission_complete_or_guard_tracking
events:
  - {t_s: 15.0, kind: motor_efficiency, motor: 0, factor: 0.75}
