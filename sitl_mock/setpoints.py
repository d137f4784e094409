"""Which offboard setpoint messages PX4 accepts, and what they mean (pure functions).

SET_ATTITUDE_TARGET (82), PX4_MAVLINK.md and rec. §9:
  type_mask bits 1/2/4 roll/pitch/yaw-rate ignore, 64 throttle ignore, 128 attitude ignore.
  * attitude ignored: the rate path, used only if BOTH roll and pitch rates are
    valid; otherwise the message is dropped entirely (neither a setpoint nor an
    offboard signal: rec. §9, type_mask 130).  Yaw rate ignored -> 0.
  * attitude valid: an attitude setpoint (q w,x,y,z, body FRD -> NED) with thrust.
  * thrust is collective, normalized 0..1 of MAX thrust; throttle ignored -> 0
    ("the vehicle falls", PX4_MAVLINK.md pitfalls).  The thrust_body extension
    is not read in the rate branch.
SET_POSITION_TARGET_LOCAL_NED (84): frame LOCAL_NED (1); type_mask bits
  1/2/4 position, 8/16/32 velocity, 64/128/256 acceleration, 1024 yaw,
  2048 yaw-rate ignore; ignored (or NaN) fields are not used.  A message that
  sets none of position, velocity and acceleration is dropped.
Both: dropped unless target_system/component are the vehicle's or 0; a
non-finite value in a used field drops the message (a guard of the mock: PX4
would fly NaNs into its controllers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Union

from nrd.link.mavlink_ids import MAV_FRAME_LOCAL_NED

__all__ = ["RateSetpoint", "AttitudeSetpoint", "PositionSetpoint", "Setpoint", "parse_attitude_target",
           "parse_position_target", "addressed_to"]

NAN = float("nan")


@dataclass(frozen=True)
class RateSetpoint:
    rates_frd_radps: tuple[float, float, float]
    thrust: float  # normalized 0..1


@dataclass(frozen=True)
class AttitudeSetpoint:
    quat_wxyz: tuple[float, float, float, float]
    thrust: float
    yaw_rate_radps: float


@dataclass(frozen=True)
class PositionSetpoint:
    """NED setpoint; NaN components are not controlled (PX4 trajectory_setpoint)."""

    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    acc_ned_mps2: tuple[float, float, float]
    yaw_rad: float
    yaw_rate_radps: float


Setpoint = Union[RateSetpoint, AttitudeSetpoint, PositionSetpoint]


def addressed_to(target_system: int, target_component: int, system_id: int, component_id: int) -> bool:
    """PX4 takes messages for its own ids or broadcast (0)."""
    return target_system in (0, system_id) and target_component in (0, component_id)


def _clamp01(v: float) -> float:
    return 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)


def parse_attitude_target(type_mask: int, q, roll_rate: float, pitch_rate: float, yaw_rate: float,
                          thrust: float) -> Optional[Setpoint]:
    """The setpoint a SET_ATTITUDE_TARGET carries, or None if PX4 drops it."""
    thr = 0.0 if type_mask & 64 else thrust
    if not math.isfinite(thr):
        return None
    if type_mask & 128:
        if type_mask & 1 or type_mask & 2:
            return None
        r = 0.0 if type_mask & 4 else yaw_rate
        if not all(math.isfinite(v) for v in (roll_rate, pitch_rate, r)):
            return None
        return RateSetpoint((float(roll_rate), float(pitch_rate), float(r)), _clamp01(float(thr)))
    qs = [float(c) for c in q]
    n = math.sqrt(sum(c * c for c in qs))
    if not all(math.isfinite(c) for c in qs) or n < 1e-6:
        return None
    r = 0.0 if type_mask & 4 or not math.isfinite(yaw_rate) else float(yaw_rate)
    return AttitudeSetpoint(tuple(c / n for c in qs), _clamp01(float(thr)), r)


def parse_position_target(coordinate_frame: int, type_mask: int, pos, vel, acc, yaw: float,
                          yaw_rate: float) -> Optional[PositionSetpoint]:
    """The setpoint a SET_POSITION_TARGET_LOCAL_NED carries, or None if dropped."""
    if coordinate_frame != MAV_FRAME_LOCAL_NED:
        return None

    def pick(values, first_bit):
        return tuple(NAN if type_mask & (first_bit << i) else float(v) for i, v in enumerate(values))

    p, v, a = pick(pos, 1), pick(vel, 8), pick(acc, 64)
    if any(math.isinf(c) for c in p + v + a):
        return None
    if all(math.isnan(c) for c in p + v + a):
        return None
    y = NAN if type_mask & 1024 else float(yaw)
    yr = NAN if type_mask & 2048 else float(yaw_rate)
    return PositionSetpoint(p, v, a, y, yr)
