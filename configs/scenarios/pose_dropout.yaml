name: pose_dropout
description: The estimator stops publishing pose (ODOMETRY, LOCAL_POSITION_NED) for 3 s at t = 20 s (mocap lost).
expects: the companion sees the pose go stale within its bound (100 ms), stops commanding and hands over to PX4 (hold / land).
outcome: guard_pose_stale
events:
  - {t_s: 20.0, kind: pose_dropout, duration_s: 3.0}
