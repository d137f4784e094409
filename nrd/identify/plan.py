"""The identification flight's schedule and reference.  Pure.

Times are seconds from the start of tracking (``MissionReference.t_track``).  :func:`excitations` lists the
windows in which :class:`nrd.identify.excite.ExcitationController` overrides the holding controller's setpoint
(settings: :mod:`nrd.identify.settings`):

    hover            [0, hover_s)
    rate p, q, r     +amp for pulse_s, recover_s, -amp for pulse_s, recover_s (in turn)
    throttle         +step for thrust_step_s, recover_s, -step for thrust_step_s, recover_s
    legs             x out and back, y out and back at leg_speed_mps over leg_length_m

:func:`reference` is the hover point held through the excitations, then the legs: each a quintic speed ramp
(``LEG_RAMP_S``), a cruise at constant velocity (the drag fit uses only the cruise, :func:`cruise_windows`), a
ramp down, a hold; analytic derivatives up to snap, as the trajectory contract requires.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

__all__ = ["Excitation", "excitations", "reference", "cruise_windows", "sequence_duration_s", "HOVER_HEIGHT_M"]

#: the hover point's height above the mission's start (the built-in hover trajectory's 1.25 m)
HOVER_HEIGHT_M = 1.25
_AXES = ("p", "q", "r")


@dataclass(frozen=True)
class Excitation:
    """One override window: ``kind`` 'rate' (``axis`` 0..2, ``value`` rad/s) or 'throttle' (``value``: added to
    the holding controller's normalized thrust), over [t0_s, t1_s) from the start of tracking."""

    t0_s: float
    t1_s: float
    kind: str
    axis: int
    value: float

    @property
    def label(self) -> str:
        return f"{_AXES[self.axis]}{self.value:+g}" if self.kind == "rate" else f"throttle{self.value:+g}"


def excitations(s) -> list[Excitation]:
    """The override windows of settings ``s`` (module docstring), in time order."""
    out, t = [], float(s.hover_s)
    for axis in range(3):
        for sign in (1.0, -1.0):
            out.append(Excitation(t, t + s.pulse_s, "rate", axis, sign * float(s.rate_amp_radps[axis])))
            t += s.pulse_s + s.recover_s
    for sign in (1.0, -1.0):
        out.append(Excitation(t, t + s.thrust_step_s, "throttle", -1, sign * float(s.thrust_step)))
        t += s.thrust_step_s + s.recover_s
    return out


def _excitation_end_s(s) -> float:
    ex = excitations(s)
    return ex[-1].t1_s + s.recover_s


#: ramp time of the legs' speed (quintic blend of the velocity: peak acceleration 1.875 v / ramp), s
LEG_RAMP_S = 1.0
#: hold between the excitations, the legs and after them, s
_HOLD_S = 1.0


def _blend(tau: float) -> tuple[float, float, float, float, float]:
    """H, h and h's first three derivatives of the quintic velocity blend h(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5
    (H = its integral from 0)."""
    t2, t3, t4 = tau * tau, tau ** 3, tau ** 4
    return (2.5 * t4 - 3.0 * t4 * tau + t3 * t3, 10 * t3 - 15 * t4 + 6 * t4 * tau, 30 * t2 - 60 * t3 + 30 * t4,
            60 * tau - 180 * t2 + 120 * t3, 60 - 360 * tau + 360 * t2)


def _ramp(t: float, v0: float, v1: float, T: float) -> np.ndarray:
    """[s, v, a, j, snap] of a speed change v0 -> v1 over T (t from the ramp's start), s(0) = 0."""
    tau = min(max(t / T, 0.0), 1.0)
    H, h, h1, h2, h3 = _blend(tau)
    dv = v1 - v0
    return np.array([v0 * t + dv * T * H, v0 + dv * h, dv / T * h1, dv / T ** 2 * h2, dv / T ** 3 * h3])


@dataclass(frozen=True)
class _Piece:
    t0: float
    T: float
    v0: float
    v1: float
    s0: float  # position along the leg's axis at t0
    axis: int


def _leg_pieces(t0: float, axis: int, length_m: float, speed: float) -> tuple[list, float]:
    """Out (accelerate, cruise, decelerate), hold, back, hold: the pieces and the end time."""
    T = LEG_RAMP_S
    cruise = max(length_m - speed * T, 0.0) / speed
    pieces, t, pos = [], t0, 0.0
    for sign in (1.0, -1.0):
        v = sign * speed
        for v0, v1, dur in ((0.0, v, T), (v, v, cruise), (v, 0.0, T)):
            pieces.append(_Piece(t, dur, v0, v1, pos, axis))
            pos += 0.5 * (v0 + v1) * dur
            t += dur
        t += _HOLD_S
    return pieces, t


class _IdentReference:
    """Hold the hover point through the excitations, then the legs (module docstring); the Trajectory contract."""

    def __init__(self, s, hover_ned_m, yaw_rad: float) -> None:
        self.name = "identify"
        self.p0 = np.asarray(hover_ned_m, dtype=float)
        self.yaw = float(yaw_rad)
        t = _excitation_end_s(s) + _HOLD_S
        self.pieces: list = []
        if s.leg_length_m > 0.0:
            for axis in (0, 1):
                pieces, t = _leg_pieces(t, axis, s.leg_length_m, s.leg_speed_mps)
                self.pieces += pieces
        self._duration = t

    @property
    def period_s(self) -> Optional[float]:
        return None

    @property
    def duration_s(self) -> float:
        return self._duration

    def sample(self, t_s: float):
        from nrd.trajectories.base import RefSample

        d = np.zeros((5, 3))
        d[0] = self.p0
        for pc in self.pieces:
            if pc.t0 <= t_s < pc.t0 + pc.T:
                k = _ramp(t_s - pc.t0, pc.v0, pc.v1, pc.T) if pc.v0 != pc.v1 else np.array(
                    [pc.v0 * (t_s - pc.t0), pc.v0, 0.0, 0.0, 0.0])
                d[1:, pc.axis] = k[1:]
                d[0, pc.axis] = self.p0[pc.axis] + pc.s0 + k[0]
                break
            if t_s >= pc.t0 + pc.T:  # a finished piece: holding (between pieces) its end point
                end = pc.s0 + 0.5 * (pc.v0 + pc.v1) * pc.T
                d[0, pc.axis] = self.p0[pc.axis] + end
        return RefSample(d[0], d[1], d[2], d[3], d[4], self.yaw, 0.0, 0.0)


def reference(s, hover_ned_m: Sequence[float], yaw_rad: float = 0.0) -> _IdentReference:
    """The tracking reference of settings ``s`` at ``hover_ned_m`` (module docstring)."""
    return _IdentReference(s, hover_ned_m, yaw_rad)


def cruise_windows(s) -> list:
    """(t0, t1, axis) of the constant-velocity parts of the legs, from the start of tracking."""
    ref = reference(s, (0.0, 0.0, 0.0))
    return [(pc.t0, pc.t0 + pc.T, pc.axis) for pc in ref.pieces if pc.v0 == pc.v1 and pc.T > 0.0]


def sequence_duration_s(s) -> float:
    """The tracking time the whole sequence needs (the mission's ``duration_s``)."""
    return reference(s, (0.0, 0.0, -HOVER_HEIGHT_M)).duration_s
