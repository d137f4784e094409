name: clock_stutter
description: "PX4 runs in bursts from t = 20 s (mid-track for the default mission), as lockstep SIH does on a starved host: 12 stalls of 50 ms, 100 ms apart, so its clock falls 0.6 s behind the companion's in 1.2 s (PX4 SITL on this project's 2-core machine fell 0.58 s behind) while its pose never gets older than the guard's 100 ms."
expects: "the companion holds its reference while PX4's clock falls behind (the mission clock, nrd.flight.clock_hold): no error spike, the mission completes, landed and disarmed; summary.json's clock_stalls reports one stall, about 0.6 s of reference time held; events.jsonl has its clock_stall start and end."
outcome: mission_complete
events:
  - {t_s: 20.0, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.1, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.2, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.3, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.4, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.5, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.6, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.7, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.8, kind: clock_stall, duration_s: 0.05}
  - {t_s: 20.9, kind: clock_stall, duration_s: 0.05}
  - {t_s: 21.0, kind: clock_stall, duration_s: 0.05}
  - {t_s: 21.1, kind: clock_stall, duration_s: 0.05}
