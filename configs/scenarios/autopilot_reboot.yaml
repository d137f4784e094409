name: autopilot_reboot
description: "PX4 restarts at t = 20 s (mid-track for the default mission): its motors stop, it comes back disarmed in AUTO.LOITER, and its time since boot starts again from 0."
expects: "the companion sees the autopilot's time since boot go back, logs the reboot, ends the mission (outcome aborted, abort reason autopilot_reboot) and says so in summary.json; it never reports a clean landing."
outcome: guard_autopilot_reboot
events:
  - {t_s: 20.0, kind: autopilot_reboot}
