name: disarm_in_air
description: "PX4 disarms in the air at t = 20 s (another system's force disarm, or a kill switch): the motors stop and the vehicle falls."
expects: "the companion sees a disarmed HEARTBEAT while EXTENDED_SYS_STATE says in the air, records disarmed_in_air, stops commanding and ends the mission as aborted; it never reports a clean landing."
outcome: disarmed_in_air
events:
  - {t_s: 20.0, kind: force_disarm}
