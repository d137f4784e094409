"""PX4's ODOMETRY checked against the autopilot's clock, the vehicle's own motion and PX4's other streams.  Pure.

Why (issue #25 rows 5 and 10): frames that carry the autopilot's ids can come from anyone on a shared UDP link
(behind a mavlink-router every frame has the router's address), so the stream's order rule alone hands the stream
to whoever stamps ahead: ODOMETRY stamped 0.3 s ahead of PX4's clock made every real frame "out of order" (929
dropped) and nrd flew on the forgery; a changed ``reset_counter`` with a 2 m jump skipped the order and stamp
checks.  :class:`OdometryCrossCheck` decides, per ODOMETRY frame, before the state cache sees it
(:mod:`nrd.pose.px4_odometry` feeds it; time injected: every call carries its receive time).

Rules, in order (each rejection is counted under its name, :data:`REJECTIONS`):

1. **Stamp ahead of PX4's clock** (``pose_rejected_stamp``, the state cache's counter of the same fault).  PX4's
   clock now is estimated from what is not ODOMETRY: the most punctual of its other stamped messages of the last
   :data:`REF_WINDOW_S` (LOCAL_POSITION_NED, ATTITUDE_QUATERNION, ATTITUDE: ``max(stamp - t_recv) + t_recv``) and
   the link's TIMESYNC once converged (``remote_from_local(t_recv)``), the larger of the two.  A frame stamped more than
   :data:`MAX_AHEAD_S` ahead of it is rejected.  Bound: a real frame's stamp is a sample time, never after
   PX4's clock when it is sent, so its lead over the estimate is at most the age of the reference sample on
   arrival (one estimator step, 8 ms, + the link, 5-14 ms p99 on PX4 SITL: PX4_MAVLINK.md "Timing") plus the
   clock skew over the window (<= 2 %, nrd.link.timesync: 20 ms): 42 ms; measured on real PX4 SITL's recording
   (/work/shared/px4_reference, 20 592 frames): 7.9 ms at most.  0.1 s is that with a margin of 2.
2. **Reset** (``pose_rejected_reset``).  A changed ``reset_counter`` (uint8, counted mod 256) is an estimator
   reset only with PX4's other signs of one: an increment of 1..:data:`MAX_RESET_STEP` (PX4's EKF2
   PublishOdometry sums five reset counts into it, quaternion, NE / D velocity, NE / D position, each + 1 a reset;
   the recording shows + 1 and + 2, all at boot) and either no jump (the frame passes rule 4 against the last one,
   at most :data:`RESET_NO_JUMP_DT_S` older: the recording's resets moved the pose <= 3.6 mm over 24-40 ms) or a
   jump that LOCAL_POSITION_NED shows too (a sample within :data:`MATCH_MAX_DT_S` of the frame consistent with it
   by rule 4's bound), within :data:`RESET_CONFIRM_S`.  Otherwise the frame is not used,
   and it is a conflict: at once if LOCAL_POSITION_NED is not streaming or frames with the old counter go on
   (PX4 never sends the old counter again), else after :data:`RESET_CONFIRM_S` without that sign.
3. **Order** (``pose_out_of_order``): a stamp not after the last used frame's is dropped, unless that one was
   received :data:`nrd.pose.source.REORDER_HOLD_S` or more before (a restart of the stream's clock).
4. **Motion** (``pose_rejected_motion``).  Consecutive poses of one vehicle obey p1 - p0 = the integral of v over
   the stamp difference dt.  The trapezoid (v0 + v1) dt / 2 is exact for constant acceleration; with |a| <= A the
   error is at most A dt^2 / 4 per axis (worst case: +A for dt/2, then -A).  Bound per axis:
   ``A dt^2 / 4 + P_NOISE`` with A = :data:`ACCEL_MAX_MPS2` (40 m/s^2: F_max / m + g is 30.0 for the x500v2,
   34.2 N / 1.69 kg, 29.8 for PX4 SIH's quad) and P_NOISE = :data:`POS_NOISE_M` (0.03 m: the largest residual of
   real PX4 SITL's recording is 11.1 mm, a ground impact included; sitl_mock's realistic noise, 2 mm per sample,
   makes 2.8 mm 1-sigma).  A frame failing it against the last used one is an estimator step only if
   LOCAL_POSITION_NED shows it (rule 2's sign, counted ``pose_steps_confirmed``: sitl_mock's ``pose_jump`` moves
   the estimate without a reset counter, where real PX4 would count one); else it is rejected.  (At a long gap
   the bound grows past use, 10 m at 1 s; a gap of used frames needs rejections or a silence, which the run rule
   and the guard's stale pose see.)
5. **Other streams** (``pose_rejected_lpn``, ``pose_rejected_attitude``), where they stream: the frame against
   the LOCAL_POSITION_NED sample nearest its stamp within :data:`MATCH_MAX_DT_S` by rule 4's bound (PX4 sends both
   from one estimate: equal at equal stamps in the recording), and its quaternion against ATTITUDE_QUATERNION /
   ATTITUDE nearest within :data:`ATT_MATCH_DT_S` (one step of PX4's 4 ms attitude grid) by
   ``ATT_NOISE_RAD + (|omega| + 1 rad/s) |dt|`` (0.1 rad; recording: 0.054 deg at equal stamps; sitl_mock's
   realistic attitude noise, 0.2 deg per sample and stream; its ground contact levels the vehicle in one step,
   6.5 deg between the streams 16 ms apart at zero rate).  A LOCAL_POSITION_NED that
   arrives after a frame was used and contradicts it counts as a rejection too (``lpn_contradicts``).

**Conflict.**  :data:`CONFLICT_COUNT` rejections within :data:`CONFLICT_WINDOW_S` (a run: a second sender
interleaved with PX4's, 10 % of a 100 Hz stream; isolated reordered or corrupt frames are counted, nothing more),
or rule 2's unconfirmed reset, set :attr:`OdometryCrossCheck.conflict` (the first reason, kept) and count
``pose_conflicts``; the guard reads it (kind ``pose_conflict``: PX4 holds on its own estimate, then lands; before
take-off the preflight refuses naming it).  It ends after :data:`CONFLICT_CLEAR_S` without a rejection.
On every nominal flight (sitl_mock, real PX4 SITL's recording) no frame is rejected.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional, Sequence

from nrd.core.numeric import all_finite
from nrd.pose.source import REORDER_HOLD_S

__all__ = ["OdometryCrossCheck", "Verdict", "REJECTIONS", "COUNTERS", "motion_residual_m", "motion_bound_m",
           "MAX_AHEAD_S", "ACCEL_MAX_MPS2", "POS_NOISE_M", "MATCH_MAX_DT_S", "ATT_MATCH_DT_S", "ATT_NOISE_RAD",
           "CONFLICT_COUNT", "CONFLICT_WINDOW_S", "CONFLICT_CLEAR_S", "RESET_CONFIRM_S", "MAX_RESET_STEP",
           "REF_WINDOW_S", "RESET_NO_JUMP_DT_S"]

MAX_AHEAD_S = 0.1
REF_WINDOW_S = 1.0
ACCEL_MAX_MPS2 = 40.0
POS_NOISE_M = 0.03
MATCH_MAX_DT_S = 0.02
ATT_NOISE_RAD = 0.1
#: the attitude streams are compared within one step of PX4's 4 ms attitude grid
ATT_MATCH_DT_S = 0.004
CONFLICT_COUNT = 10
CONFLICT_WINDOW_S = 1.0
#: a conflict ends after this long without a rejection (an idle ``nrd serve`` may fly again; in flight the guard
#: has latched it)
CONFLICT_CLEAR_S = 10.0
RESET_CONFIRM_S = 0.3
MAX_RESET_STEP = 5
#: a reset "does not jump" only judged against a frame at most this much older (the recording's: 24-40 ms)
RESET_NO_JUMP_DT_S = 0.1
#: a stream whose newest sample is older than this is "not streaming"
_STREAM_ON_S = 1.0

#: the rejection counters, one per rule
REJECTIONS = ("pose_rejected_stamp", "pose_rejected_reset", "pose_out_of_order", "pose_rejected_motion",
              "pose_rejected_lpn", "pose_rejected_attitude", "lpn_contradicts")
#: every counter this module increments
COUNTERS = REJECTIONS + ("pose_conflicts", "pose_steps_confirmed", "pose_resets_confirmed")

Vec3 = Sequence[float]


@dataclass(frozen=True)
class Verdict:
    """Use the frame or not; ``reason``: the counter of a rejection ('' when used)."""

    use: bool
    reason: str = ""
    detail: str = ""


_USE = Verdict(True)


class _Sample:
    __slots__ = ("t_recv", "stamp", "p", "v", "q", "w", "reset")

    def __init__(self, t_recv, stamp, p=None, v=None, q=None, w=None, reset=0):
        self.t_recv, self.stamp, self.p, self.v, self.q, self.w, self.reset = t_recv, stamp, p, v, q, w, reset


def motion_bound_m(dt_s: float) -> float:
    """Rule 4's bound per axis for a stamp difference ``dt_s``: A dt^2 / 4 + P_NOISE."""
    return ACCEL_MAX_MPS2 * dt_s * dt_s / 4.0 + POS_NOISE_M


def motion_residual_m(p0: Vec3, v0: Vec3, t0: float, p1: Vec3, v1: Vec3, t1: float) -> float:
    """max over the axes of |p1 - p0 - (v0 + v1) (t1 - t0) / 2| (rule 4)."""
    h = 0.5 * (t1 - t0)
    return max(abs(p1[0] - p0[0] - (v0[0] + v1[0]) * h), abs(p1[1] - p0[1] - (v0[1] + v1[1]) * h),
               abs(p1[2] - p0[2] - (v0[2] + v1[2]) * h))


def _quat_angle(a: Sequence[float], b: Sequence[float]) -> float:
    """Rotation angle between two attitudes given as quaternions (any norm, either sign): 2 acos |a.b| / |a||b|."""
    na = math.sqrt(sum(x * x for x in a))
    nb = math.sqrt(sum(x * x for x in b))
    if na <= 0.0 or nb <= 0.0:
        return math.pi
    d = abs(sum(x * y for x, y in zip(a, b))) / (na * nb)
    return 2.0 * math.acos(min(1.0, d))


class OdometryCrossCheck:
    """The rules of the module docstring over one autopilot's ODOMETRY stream.  No clock, no I/O.

    Feed every LOCAL_POSITION_NED (:meth:`on_local_position`) and ATTITUDE_QUATERNION / ATTITUDE
    (:meth:`on_attitude`) of the autopilot; ask :meth:`check` for each ODOMETRY frame and tell
    :meth:`accepted` when one was used.  ``counters`` is incremented in place; ``conflict`` is the first
    conflict's reason (None: none).  ``timesync``: an object with ``converged`` and ``remote_from_local(t)``
    (nrd.link.timesync.TimeSync), or None.
    """

    def __init__(self, counters: Optional[dict] = None, timesync: Any = None) -> None:
        self.counters: dict = counters if counters is not None else {}
        for k in COUNTERS:
            self.counters.setdefault(k, 0)
        self.timesync = timesync
        self.conflict: Optional[str] = None
        self.conflict_t: Optional[float] = None
        #: the largest residual / bound of every frame that passed, per rule (motion, lpn, attitude, and the lead
        #: over PX4's clock / MAX_AHEAD_S): how close a nominal flight comes to a false positive (< 1: none)
        self.largest: dict[str, float] = {"ahead": -math.inf, "motion": 0.0, "lpn": 0.0, "attitude": 0.0}
        self._last: Optional[_Sample] = None  # the last used frame
        self._used: deque = deque(maxlen=16)  # recently used frames, for a late LOCAL_POSITION_NED
        self._lpn: deque = deque(maxlen=16)
        self._att: deque = deque(maxlen=16)
        self._refs: deque = deque()  # (t_recv, stamp - t_recv) of the other stamped messages
        self._rejections: deque = deque()  # receive times of recent rejections
        self._pending: Optional[_Sample] = None  # an unconfirmed reset: the newest frame with the new counter
        self._pending_since: float = math.nan
        self._evidence_t: float = -math.inf  # the last rejection or conflict while in conflict

    # ------------------------------------------------------------------ the other streams

    def _ref(self, t_recv: float, stamp: float) -> None:
        """Keep the window's running maximum of stamp - t_recv (a monotonic deque: each entry beats every later
        one's offset, so the first is the maximum)."""
        refs = self._refs
        off = stamp - t_recv
        while refs and refs[-1][1] <= off:
            refs.pop()
        refs.append((t_recv, off))

    def on_local_position(self, t_recv: float, stamp_s: float, pos: Vec3, vel: Vec3) -> None:
        """A LOCAL_POSITION_NED of the autopilot (time_boot_ms * 1e-3)."""
        if not all_finite(t_recv, stamp_s, *pos, *vel):
            return
        s = _Sample(float(t_recv), float(stamp_s), tuple(map(float, pos)), tuple(map(float, vel)))
        self._ref(s.t_recv, s.stamp)
        self._lpn.append(s)
        for u in reversed(self._used):  # a frame already used that this sample contradicts (newest first)
            if u.stamp < s.stamp - MATCH_MAX_DT_S:
                break
            if abs(u.stamp - s.stamp) <= MATCH_MAX_DT_S and not self._consistent(u, s):
                self._reject(s.t_recv, "lpn_contradicts")
                break
        self._confirm_pending(s.t_recv)

    def on_attitude(self, t_recv: float, stamp_s: float, quat_wxyz: Sequence[float]) -> None:
        """An ATTITUDE_QUATERNION (or ATTITUDE converted to a quaternion) of the autopilot."""
        if not all_finite(t_recv, stamp_s, *quat_wxyz) or len(quat_wxyz) != 4:
            return
        self._ref(float(t_recv), float(stamp_s))
        self._att.append(_Sample(float(t_recv), float(stamp_s), q=tuple(map(float, quat_wxyz))))

    # ------------------------------------------------------------------ rules

    def px4_now_s(self, t_recv: float) -> Optional[float]:
        """Rule 1's estimate of PX4's clock at local time ``t_recv`` (None: no reference)."""
        est = None
        refs = self._refs
        while refs and refs[0][0] < t_recv - REF_WINDOW_S:
            refs.popleft()
        if refs:
            est = refs[0][1] + t_recv
        ts = self.timesync
        if ts is not None and getattr(ts, "converged", False):
            try:
                remote = float(ts.remote_from_local(t_recv))
            except (TypeError, ValueError, ArithmeticError):
                remote = math.nan
            if math.isfinite(remote):
                est = remote if est is None else max(est, remote)
        return est

    def _streaming(self, buf: deque, t_recv: float) -> bool:
        return bool(buf) and t_recv - buf[-1].t_recv <= _STREAM_ON_S

    def _nearest(self, buf: deque, stamp: float, t_recv: float, within: float = MATCH_MAX_DT_S) -> Optional[_Sample]:
        best = None
        for s in reversed(buf):  # newest first; the stream's stamps rise, so stop once they are too early
            if s.stamp < stamp - within or t_recv - s.t_recv > _STREAM_ON_S:
                break
            d = abs(s.stamp - stamp)
            if d <= within and (best is None or d < abs(best.stamp - stamp)):
                best = s
        return best

    @staticmethod
    def _consistent(a: _Sample, b: _Sample) -> bool:
        return motion_residual_m(a.p, a.v, a.stamp, b.p, b.v, b.stamp) <= motion_bound_m(abs(b.stamp - a.stamp))

    def _lpn_shows(self, s: _Sample) -> bool:
        m = self._nearest(self._lpn, s.stamp, s.t_recv)
        return m is not None and self._consistent(m, s)

    def _reject(self, t_recv: float, reason: str, detail: str = "", *, run: bool = True,
                count: bool = True) -> Verdict:
        if count:
            self.counters[reason] = self.counters.get(reason, 0) + 1
        if self.conflict is not None:
            self._evidence_t = t_recv
        if not run:
            return Verdict(False, reason, detail)
        rej = self._rejections
        rej.append(t_recv)
        while rej and rej[0] <= t_recv - CONFLICT_WINDOW_S:
            rej.popleft()
        if len(rej) >= CONFLICT_COUNT:
            self._declare(t_recv, f"{len(rej)} ODOMETRY frames rejected within {CONFLICT_WINDOW_S:g} s (the last: "
                                  f"{reason}{': ' + detail if detail else ''}): another sender on the link stamps "
                                  "frames with the autopilot's ids")
            rej.clear()
        return Verdict(False, reason, detail)

    def _declare(self, t_recv: float, reason: str) -> None:
        self.counters["pose_conflicts"] += 1
        self._evidence_t = t_recv
        if self.conflict is None:
            self.conflict, self.conflict_t = reason, t_recv

    def _expire(self, t_recv: float) -> None:
        """A conflict ends after CONFLICT_CLEAR_S without a rejection (the guard has latched it in flight)."""
        if self.conflict is not None and t_recv - self._evidence_t > CONFLICT_CLEAR_S:
            self.conflict = self.conflict_t = None

    def _confirm_pending(self, t_recv: float) -> None:
        """An unconfirmed reset: believed once LOCAL_POSITION_NED shows it, a conflict after RESET_CONFIRM_S."""
        p = self._pending
        if p is None:
            return
        if self._lpn_shows(p):
            self.counters["pose_resets_confirmed"] += 1
            self._last = p  # the new counter's frames follow it (rule 4)
            self._pending = None
        elif t_recv - self._pending_since > RESET_CONFIRM_S:
            self._pending = None
            self._declare(t_recv, f"ODOMETRY reset_counter changed to {p.reset} with a jump that LOCAL_POSITION_NED "
                                  f"did not show within {RESET_CONFIRM_S:g} s: not an estimator reset")

    def check(self, t_recv: float, stamp_s: float, pos: Vec3, vel: Vec3, quat_wxyz: Sequence[float],
              omega: Vec3, reset_counter: int) -> Verdict:
        """The verdict on one ODOMETRY frame (module docstring).  A non-finite frame is left to the state cache's
        accept rules (used: they reject it)."""
        if not all_finite(t_recv, stamp_s, *pos, *vel, *quat_wxyz, *omega) or len(quat_wxyz) != 4:
            return _USE
        s = _Sample(float(t_recv), float(stamp_s), tuple(map(float, pos)), tuple(map(float, vel)),
                    tuple(map(float, quat_wxyz)), tuple(map(float, omega)), int(reset_counter))
        self._expire(s.t_recv)
        self._confirm_pending(s.t_recv)
        # 1. ahead of PX4's clock
        now = self.px4_now_s(s.t_recv)
        if now is not None:
            if s.stamp - now > MAX_AHEAD_S:
                return self._reject(s.t_recv, "pose_rejected_stamp",
                                    f"stamped {s.stamp - now:.3f} s ahead of PX4's clock (bound {MAX_AHEAD_S:g} s)")
            self._note("ahead", (s.stamp - now) / MAX_AHEAD_S)
        last = self._last
        fresh = last is None or s.t_recv - last.t_recv >= REORDER_HOLD_S
        # 2. reset
        if last is not None and s.reset != last.reset and (not fresh or self.conflict is not None):
            return self._check_reset(s, last)  # after a conflict a silence does not make a new counter believed
        if self._pending is not None and last is not None and s.reset == last.reset:
            self._pending = None  # the old counter goes on: PX4 did not reset
            self._declare(s.t_recv, f"ODOMETRY reset_counter {last.reset} goes on after frames with another "
                                    "counter: two senders, not an estimator reset")
        if fresh:
            return self._others(s)
        # 3. order
        if s.stamp <= last.stamp:
            return self._reject(s.t_recv, "pose_out_of_order",
                                f"stamp {s.stamp:.6f} s not after the last used {last.stamp:.6f} s")
        # 4. motion
        dt = s.stamp - last.stamp
        r, b = motion_residual_m(last.p, last.v, last.stamp, s.p, s.v, s.stamp), motion_bound_m(dt)
        if r > b:
            if not self._lpn_shows(s):
                return self._reject(s.t_recv, "pose_rejected_motion",
                                    f"moved {r:.3f} m off its own velocity over {dt * 1000:.0f} ms (bound {b:.3f} m)")
            self.counters["pose_steps_confirmed"] += 1
        else:
            self._note("motion", r / b)
        return self._others(s)

    def rejected_elsewhere(self, t_recv: float, reason: str) -> None:
        """A frame this check let through was rejected by the state cache's accept rules (``reason``, counted
        there): it counts towards a run all the same."""
        self._reject(float(t_recv), reason, "by the state cache's accept rules", count=False)

    def _check_reset(self, s: _Sample, last: _Sample) -> Verdict:
        step = (s.reset - last.reset) % 256
        if not 1 <= step <= MAX_RESET_STEP:
            self._declare(s.t_recv, f"ODOMETRY reset_counter jumped {last.reset} -> {s.reset} (+{step}; PX4 counts "
                                    f"1..{MAX_RESET_STEP} a reset): not an estimator reset")
            return self._reject(s.t_recv, "pose_rejected_reset", f"reset_counter +{step}")
        dt = s.stamp - last.stamp
        if 0.0 < dt <= RESET_NO_JUMP_DT_S and self._consistent(last, s):
            return self._others(s)  # a reset that does not move the pose (PX4's boot-time resets)
        if self._lpn_shows(s):
            self.counters["pose_resets_confirmed"] += 1
            self._pending = None
            return self._others(s)
        detail = f"reset_counter {last.reset} -> {s.reset} with a jump"
        if not self._streaming(self._lpn, s.t_recv):
            self._declare(s.t_recv, f"ODOMETRY {detail}, and no LOCAL_POSITION_NED to show it: not believed")
            return self._reject(s.t_recv, "pose_rejected_reset", detail)
        if self._pending is None or self._pending.reset != s.reset:
            self._pending_since = s.t_recv
        self._pending = s  # waits for LOCAL_POSITION_NED (RESET_CONFIRM_S), not counted towards a run meanwhile
        return self._reject(s.t_recv, "pose_rejected_reset", detail, run=False)

    def _others(self, s: _Sample) -> Verdict:
        """Rule 5: LOCAL_POSITION_NED and the attitude streams near the frame's stamp."""
        m = self._nearest(self._lpn, s.stamp, s.t_recv)
        if m is not None:
            r = motion_residual_m(m.p, m.v, m.stamp, s.p, s.v, s.stamp)
            if r > motion_bound_m(abs(s.stamp - m.stamp)):
                return self._reject(s.t_recv, "pose_rejected_lpn",
                                    f"{r:.3f} m from LOCAL_POSITION_NED at {1000 * (s.stamp - m.stamp):+.0f} ms")
            self._note("lpn", r / motion_bound_m(abs(s.stamp - m.stamp)))
        a = self._nearest(self._att, s.stamp, s.t_recv, ATT_MATCH_DT_S)
        if a is not None:
            dt = abs(s.stamp - a.stamp)
            bound = ATT_NOISE_RAD + (math.sqrt(sum(x * x for x in s.w)) + 1.0) * dt
            ang = _quat_angle(s.q, a.q)
            if ang > bound:
                return self._reject(s.t_recv, "pose_rejected_attitude",
                                    f"attitude {math.degrees(ang):.1f} deg from PX4's attitude stream "
                                    f"(bound {math.degrees(bound):.1f} deg)")
            self._note("attitude", ang / bound)
        return _USE

    def _note(self, rule: str, ratio: float) -> None:
        if ratio > self.largest[rule]:
            self.largest[rule] = ratio

    def accepted(self, t_recv: float, stamp_s: float, pos: Vec3, vel: Vec3, reset_counter: int) -> None:
        """The frame just checked was used (the state cache kept it): the next ones are judged against it."""
        s = _Sample(float(t_recv), float(stamp_s), tuple(map(float, pos)), tuple(map(float, vel)),
                    reset=int(reset_counter))
        self._last = s
        self._used.append(s)
