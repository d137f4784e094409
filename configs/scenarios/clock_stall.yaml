name: clock_stall
description: "PX4 and its simulator stand still for 0.5 s at t = 20 s (mid-track for the default mission), as a SIGSTOP of PX4 SITL or a host stall does to lockstep SIH: nothing is sent meanwhile, the companion's bytes wait, and PX4's stamps resume where they stopped, 0.5 s behind the companion's clock from then on."
expects: "with the default guard the pose goes stale after 100 ms and PX4 holds, then lands (outcome aborted, pose_stale). With guard.pose_timeout_s above the stall the companion holds its reference while PX4's clock stands still (the mission clock, nrd.flight.clock_hold), flies on without an error spike and completes; summary.json's clock_stalls reports one stall of about 0.5 s."
outcome: guard_pose_stale
events:
  - {t_s: 20.0, kind: clock_stall, duration_s: 0.5}
