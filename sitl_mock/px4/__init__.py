"""PX4's multicopter controllers for sitl_mock: pure, deterministic, PX4 defaults.

* :mod:`.params`: ``Px4Params``, the PX4 parameter store (names, defaults, PARAM_VALUE map).
* :mod:`.rate_control`: gyro filters (IMU_GYRO_CUTOFF / IMU_DGYRO_CUTOFF), the K-form rate
  PID, and ``RateLoop`` (filter -> PID -> allocation, one tick).
* :mod:`.allocation`: quad-X effectiveness, PX4's normalized pseudo-inverse, MC_AIRMODE
  desaturation and the saturation flags for the rate integrators.
* :mod:`.attitude_control`: the quaternion attitude P controller (reduced attitude, yaw weight).
* :mod:`.position_control`: the position/velocity/acceleration cascade (the PX4 baseline) and
  the AUTO takeoff / hold / land setpoint helpers.
"""

from sitl_mock.px4.allocation import AllocationResult, Allocator
from sitl_mock.px4.attitude_control import AttitudeController
from sitl_mock.px4.params import Px4Params, load_px4_params
from sitl_mock.px4.position_control import (
    PositionController,
    TrajectorySetpoint,
    hold_setpoint,
    land_setpoint,
    takeoff_setpoint,
)
from sitl_mock.px4.rate_control import GyroFilter, RateController, RateLoop

__all__ = [
    "AllocationResult",
    "Allocator",
    "AttitudeController",
    "GyroFilter",
    "PositionController",
    "Px4Params",
    "RateController",
    "RateLoop",
    "TrajectorySetpoint",
    "hold_setpoint",
    "land_setpoint",
    "load_px4_params",
    "takeoff_setpoint",
]
