name: airborne_at_start
description: "Someone else arms the vehicle and takes off (AUTO.TAKEOFF to MIS_TAKEOFF_ALT, then AUTO.LOITER) at t = 4.6 s, before nrd has commanded anything."
expects: "nrd finds the vehicle armed and in the air and refuses it (preflight, nothing sent; PX4 keeps it in its own mode); with --takeover it streams a hold at the pose it found, switches to OFFBOARD, skips arming, flies the mission from that hold, lands and disarms."
outcome: preflight_refused
events:
  - {t_s: 4.6, kind: pilot_takeoff}
