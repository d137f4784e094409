name: link_outage_long
description: The companion-to-autopilot link is cut for 5 s at t = 20 s (setpoints stop reaching PX4).
expects: PX4's offboard-loss failsafe engages (AUTO.RTL ~1.1 s after the last setpoint) and holds the vehicle for seconds; the companion sees the mode change confirmed by consecutive HEARTBEATs (guard.mode_lost_heartbeats) and stops commanding, leaving PX4's failsafe in control.
outcome: guard_mode_lost
events:
  - {t_s: 20.0, kind: link_outage, duration_s: 5.0, direction: uplink}
