name: link_outage
description: The companion-to-autopilot link is cut for 2.5 s at t = 20 s (setpoints stop reaching PX4).
expects: PX4's offboard-loss failsafe engages (AUTO.RTL ~1.1 s after the last setpoint); when the link returns PX4 re-enters OFFBOARD by itself; the companion must notice the mode change and take the safe path.
outcome: guard_mode_lost
events:
  - {t_s: 20.0, kind: link_outage, duration_s: 2.5, direction: uplink}
