name: heartbeat_loss
description: The autopilot stops sending HEARTBEAT for 5 s at t = 20 s (everything else keeps streaming).
expects: the companion treats the autopilot as lost and exits safely (hold then land).
outcome: guard_heartbeat_lost
events:
  - {t_s: 20.0, kind: heartbeat_stop, duration_s: 5.0}
