name: push
description: >
  A 1 m/s North push on the true body 18 s after boot (the 4th second of tracking in a default mission):
  an impulse of m x 1 m/s (true mass) spread over 0.1 s as a constant force, in the physics.
expects: the companion is knocked off the reference, recovers, flies its mission, lands and disarms.
outcome: mission_complete
events:
  - {t_s: 18.0, kind: push, dv_mps: [1.0, 0.0, 0.0], duration_s: 0.1}
