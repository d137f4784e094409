"""sitl_mock: a scripted PX4-like MAVLink autopilot with quadrotor physics (issue #3)."""
