"""PX4's multicopter controllers for sitl_mock (pure, deterministic; see each module)."""
