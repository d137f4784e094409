"""PX4's own pose over MAVLink: ODOMETRY, else LOCAL_POSITION_NED + ATTITUDE_QUATERNION.

A message-fed :class:`~nrd.pose.source.MessagePoseSource` (no task of its own):
the state cache routes the autopilot's ODOMETRY, LOCAL_POSITION_NED and
ATTITUDE_QUATERNION to :meth:`Px4PoseSource.on_message`, which builds
:class:`~nrd.pose.source.Pose` samples and hands them to ``sink.accept_pose``.

Rules (PX4_MAVLINK.md, MAVLink common.xml, the PX4 SITL recording):

* ODOMETRY (331) with ``frame_id`` MAV_FRAME_LOCAL_NED (1).  The velocity frame is
  ``child_frame_id``: LOCAL_NED (1) as current PX4 sends it (recording: frame 1 /
  child 1), BODY_FRD (12) as PX4 <= 1.13 sent it, rotated to NED with
  ``v_ned = R(q) v_frd`` (:func:`nrd.core.frames.rotmat_rows_from_quat`).  Other
  frames are rejected (``pose_rejected_frame``); ``quality == -1`` (common.xml:
  odometry failed) is rejected (``pose_rejected_failed``); a ``q`` that is not 4
  values is ``pose_rejected_quat``.
* Without an accepted ODOMETRY for ``odometry_preferred_s``, a pose is made on each
  LOCAL_POSITION_NED from it and the latest ATTITUDE_QUATERNION received within
  ``fallback_max_skew_s`` of it; an ATTITUDE_QUATERNION with a NaN/inf value or a
  norm not within 10 % of 1 is not kept (``attitude_rejected``).  While the fallback
  is the pose source an ATTITUDE_QUATERNION refreshes the cache's ``age('attitude')``
  (``sink.note_attitude``).
* ``t_sample_s`` is the autopilot's stamp: ``time_usec * 1e-6`` or ``time_boot_ms * 1e-3``.
* Time mapping: :func:`nrd.link.timesync.pose_time_s` with the link's TIMESYNC
  estimator (``timesync``, given by the session): the stamp through the offset once
  converged, before that the receive time minus half the median round trip (or
  ``default_latency_s`` with no reply yet).

* Every ODOMETRY frame passes :class:`nrd.pose.crosscheck.OdometryCrossCheck` first (its stamp against PX4's
  clock from the other streams and TIMESYNC, a reset counter only with PX4's other signs of a reset, the order,
  the vehicle's own motion, LOCAL_POSITION_NED and the attitude streams); LOCAL_POSITION_NED,
  ATTITUDE_QUATERNION and ATTITUDE (if streamed) feed it.  A rejected frame is counted under the rule's name and
  not used; a run of them, or an unbelieved reset, is :attr:`Px4PoseSource.pose_conflict` (the guard's
  ``pose_conflict``: PX4 holds, then lands).

The accept rules shared by every source (:func:`nrd.pose.source.check_pose`) are the
sink's business.  Rejections counted here go to ``counters`` (the state cache's,
so they keep their names in the flight log).
"""

from __future__ import annotations

import math
from typing import Any, Optional

from nrd.core.frames import quat_from_euler, rotmat_rows_from_quat
from nrd.core.numeric import all_finite
from nrd.link.mavlink_ids import MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED
from nrd.link.timesync import pose_time_s
from nrd.pose.crosscheck import COUNTERS as CROSSCHECK_COUNTERS
from nrd.pose.crosscheck import OdometryCrossCheck
from nrd.pose.source import QUAT_NORM_TOL, Pose, PoseSink, Quat, Vec3

__all__ = ["Px4PoseSource", "SOURCE_ODOMETRY", "SOURCE_FALLBACK", "COUNTERS"]

SOURCE_ODOMETRY = "ODOMETRY"
SOURCE_FALLBACK = "LOCAL_POSITION_NED+ATTITUDE_QUATERNION"

#: the counters this source increments
COUNTERS = ("pose_rejected_frame", "pose_rejected_failed", "pose_rejected_quat", "attitude_rejected") + tuple(
    k for k in CROSSCHECK_COUNTERS if k != "pose_out_of_order")


class Px4PoseSource:
    """PX4's pose from the autopilot's MAVLink stream (module docstring)."""

    name = "px4"
    message_types = ("ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ATTITUDE")

    def __init__(self, sink: PoseSink, clock: Any = None, *, counters: Optional[dict] = None,
                 odometry_preferred_s: float = 0.5, fallback_max_skew_s: float = 0.1, timesync: Any = None) -> None:
        self.sink = sink
        self.odometry_preferred_s = float(odometry_preferred_s)
        self.fallback_max_skew_s = float(fallback_max_skew_s)
        self.counters: dict = counters if counters is not None else {}
        for k in COUNTERS:
            self.counters.setdefault(k, 0)
        #: the ODOMETRY cross-check (rows 5 and 10 of issue #25), counting into the same counters
        self.crosscheck = OdometryCrossCheck(self.counters)
        self.timesync = timesync  #: the link's :class:`nrd.link.timesync.TimeSync` (None: receive time only)
        self._last_odometry_t: float = -math.inf
        self._attitude: Optional[tuple[float, float, Quat, Vec3]] = None  # (t_recv, t_sample, q, omega) from AQ
        self._handlers = {
            "ODOMETRY": self._on_odometry,
            "LOCAL_POSITION_NED": self._on_local_position,
            "ATTITUDE_QUATERNION": self._on_attitude_quaternion,
            "ATTITUDE": self._on_attitude,
        }

    @property
    def timesync(self) -> Any:
        return self._timesync

    @timesync.setter
    def timesync(self, value: Any) -> None:
        self._timesync = value
        self.crosscheck.timesync = value

    @property
    def pose_conflict(self) -> Optional[str]:
        """Why this source's ODOMETRY stream cannot be trusted (:mod:`nrd.pose.crosscheck`), None if it can."""
        return self.crosscheck.conflict

    # ------------------------------------------------------------------ PoseSource

    async def start(self) -> None:
        """Nothing to start: the state cache feeds the messages."""

    async def stop(self) -> None:
        """Nothing to stop."""

    def pose_time_s(self, pose: Pose, default_latency_s: float = 0.0) -> float:
        """The local-clock time ``pose`` describes: :func:`nrd.link.timesync.pose_time_s`."""
        return pose_time_s(pose, self.timesync, default_latency_s)

    def on_message(self, msg: Any, t_recv: float) -> bool:
        """One of ``message_types`` from the autopilot; True if it changed the state."""
        handler = self._handlers.get(msg.get_type())
        return False if handler is None else handler(msg, t_recv)

    # ------------------------------------------------------------------ messages

    def _pose(self, t_recv: float, t_sample: float, p: Vec3, v: Vec3, q, w: Vec3, source: str, reset: int) -> bool:
        return self.sink.accept_pose(Pose(t_recv, t_sample, p, v, q, w, source, reset, self.name))

    def _on_odometry(self, msg, t_recv: float) -> bool:
        c = self.counters
        frame, child = int(msg.frame_id), int(msg.child_frame_id)
        if frame != MAV_FRAME_LOCAL_NED or child not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD):
            c["pose_rejected_frame"] += 1
            return False
        if int(msg.quality) == -1:
            c["pose_rejected_failed"] += 1
            return False
        q = tuple(float(x) for x in msg.q)
        if len(q) != 4:
            c["pose_rejected_quat"] += 1
            return False
        p = (float(msg.x), float(msg.y), float(msg.z))
        v = (float(msg.vx), float(msg.vy), float(msg.vz))
        w = (float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))
        if child == MAV_FRAME_BODY_FRD and all_finite(*q, *v):
            n = math.sqrt(sum(x * x for x in q))
            if n > 0.0:
                r = rotmat_rows_from_quat(q[0] / n, q[1] / n, q[2] / n, q[3] / n)
                v = (r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
                     r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
                     r[6] * v[0] + r[7] * v[1] + r[8] * v[2])
        stamp, reset = int(msg.time_usec) * 1e-6, int(msg.reset_counter)
        if not self.crosscheck.check(t_recv, stamp, p, v, q, w, reset).use:
            return False
        c = self.counters
        order_before = c.get("pose_out_of_order", 0) + c.get("pose_rejected_stamp", 0)
        ok = self._pose(t_recv, stamp, p, v, q, w, SOURCE_ODOMETRY, reset)
        if ok:
            self._last_odometry_t = t_recv
            self.crosscheck.accepted(t_recv, stamp, p, v, reset)
        elif c.get("pose_out_of_order", 0) + c.get("pose_rejected_stamp", 0) > order_before:
            self.crosscheck.rejected_elsewhere(t_recv, "the state cache's order or stamp rule")
        return ok

    def _on_attitude(self, msg, t_recv: float) -> bool:
        """ATTITUDE (off in the shipped configs): only a reference for the cross-check."""
        e = (float(msg.roll), float(msg.pitch), float(msg.yaw))
        if all_finite(*e):
            q = quat_from_euler(*e)
            self.crosscheck.on_attitude(t_recv, int(msg.time_boot_ms) * 1e-3, tuple(float(x) for x in q))
        return False

    def _on_attitude_quaternion(self, msg, t_recv: float) -> bool:
        q = (float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4))
        w = (float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))
        if not all_finite(*q, *w) or abs(math.sqrt(sum(x * x for x in q)) - 1.0) > QUAT_NORM_TOL:
            self.counters["attitude_rejected"] += 1
            return False
        self._attitude = (t_recv, int(msg.time_boot_ms) * 1e-3, q, w)
        self.crosscheck.on_attitude(t_recv, self._attitude[1], q)
        if t_recv - self._last_odometry_t > self.odometry_preferred_s:
            note = getattr(self.sink, "note_attitude", None)
            if note is not None:
                note(self.name, t_recv)
        return True

    def _on_local_position(self, msg, t_recv: float) -> bool:
        p = (float(msg.x), float(msg.y), float(msg.z))
        v = (float(msg.vx), float(msg.vy), float(msg.vz))
        self.crosscheck.on_local_position(t_recv, int(msg.time_boot_ms) * 1e-3, p, v)
        if t_recv - self._last_odometry_t <= self.odometry_preferred_s:
            return False  # ODOMETRY is flowing: it is the pose source
        att = self._attitude
        if att is None or abs(t_recv - att[0]) > self.fallback_max_skew_s:
            return False
        return self._pose(t_recv, int(msg.time_boot_ms) * 1e-3, p, v, att[2], att[3], SOURCE_FALLBACK, 0)
