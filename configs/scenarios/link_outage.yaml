name: link_outage
description: The companion-to-autopilot link is cut for 2.5 s at t = 20 s (setpoints stop reaching PX4).
expects: PX4's offboard-loss failsafe engages (AUTO.RTL ~1.1 s after the last setpoint); when the link returns PX4 re-enters OFFBOARD by itself ~0.1 s later. The companion logs the one AUTO.RTL HEARTBEAT but does not take it as a takeover (one HEARTBEAT is no confirmation, see guard.mode_lost_heartbeats), so the mission goes on and completes; a longer outage (link_outage_long) is confirmed and ends in mode_lost.
outcome: mission_complete
events:
  - {t_s: 20.0, kind: link_outage, duration_s: 2.5, direction: uplink}
