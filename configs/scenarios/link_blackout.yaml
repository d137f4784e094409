name: link_blackout
description: "The link is silent both ways for 3 s at t = 20 s: nothing reaches PX4 and nothing reaches the companion."
expects: "PX4's offboard-loss failsafe takes over (AUTO.RTL ~1.1 s after the last setpoint); the companion sees the pose go stale and takes its safe path; the commands it sends into the blackout are lost, so it re-sends them until PX4 confirms the mode, and once the link is back it lands the vehicle itself (AUTO.LAND, acknowledged), landed and disarmed."
outcome: guard_pose_stale
events:
  - {t_s: 20.0, kind: link_outage, duration_s: 3.0, direction: both}
