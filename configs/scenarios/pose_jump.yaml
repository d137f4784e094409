name: pose_jump
description: >
  The reported position steps 10 cm North 18 s after boot, like an estimator reset (the truth does not move).
expects: the companion follows the reported pose back to the reference (the vehicle ends 10 cm off), flies its mission, lands and disarms.
outcome: mission_complete
events:
  - {t_s: 18.0, kind: pose_jump, offset_ned_m: [0.1, 0.0, 0.0]}
