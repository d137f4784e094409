"""The pose-source seam: where the vehicle's pose comes from, and the rules every pose obeys.

A **pose source** delivers :class:`Pose` samples of the vehicle: PX4's own
estimate over MAVLink (:mod:`nrd.pose.px4_odometry`), later a motion-capture
system (OptiTrack NatNet, Qualisys QTM, Vicon).  The contract:

* **Identity.**  A source has a ``name``, its key in :data:`nrd.pose.POSE_SOURCES`
  and what the config's ``pose.source`` names; every Pose it builds carries it in
  :attr:`Pose.provider`.  ``Pose.source`` is the stream within the source (PX4:
  ``'ODOMETRY'`` or ``'LOCAL_POSITION_NED+ATTITUDE_QUATERNION'``); the reorder rule
  is kept per ``(provider, source)`` stream.
* **Hand-over.**  Poses reach the state cache through ONE call,
  ``sink.accept_pose(pose) -> bool`` (:class:`PoseSink`;
  :meth:`nrd.telemetry.state.VehicleState.accept_pose`), on the thread of the
  daemon's event loop.  The cache applies :func:`check_pose` to every source alike
  and takes ``vehicle.pose`` only from the configured authoritative source; a valid
  pose of another source is kept in ``vehicle.poses_by_source[name]`` and counted,
  never mixed in.  A source attaches itself with ``vehicle.add_source(source)``
  (the PX4 source is built in); a pose whose provider is not attached is rejected.
* **Lifecycle.**  ``await start()`` / ``await stop()`` (idempotent).  A
  *message-fed* source (:class:`MessagePoseSource`, PX4) has no task of its own:
  it lists the MAVLink ``message_types`` it reads and the state cache routes them
  (from the autopilot only) to ``on_message(msg, t_recv) -> bool``; its start and
  stop do nothing.  A *socket or thread* source (mocap) opens its client in
  ``start`` and closes it in ``stop``; an asyncio source calls ``accept_pose``
  from its protocol callbacks, a thread source must hop onto the loop:
  ``loop.call_soon_threadsafe(sink.accept_pose, pose)`` (the cache is not
  thread-safe).
* **Time.**  ``t_recv`` is when the sample reached the daemon, on the daemon's
  injected clock (``clock.now()`` in the callback); ``t_sample_s`` is the stamp in
  the source's own clock (PX4 boot time, the mocap's frame time).  The source alone
  knows how its clock maps to the daemon's: ``pose_time_s(pose, default_latency_s)``
  is the daemon-clock time the pose describes (PX4: the TIMESYNC offset, before it
  converges the receive time minus half the round trip; mocap: the capture time
  from its latency report).  The cache clamps it to ``<= t_recv``
  (:meth:`~nrd.telemetry.state.VehicleState.pose_time_s`).

The accept rules (:func:`check_pose`, pure; PX4_MAVLINK.md, the PX4 SITL recording):
a pose with a NaN/inf value or one that is not a number, a position, velocity or
rate that is not 3 values or a quaternion that is not 4 (``shape``), a quaternion
whose norm is not within 10 % of 1 (``quat``), or implausible magnitudes
(|p| > 1e5 m, |v| > 1e3 m/s, |omega| > 1e3 rad/s per axis: ``range``) is rejected;
a sample not newer than the last accepted one of its stream (reordered or
duplicated datagrams) is dropped unless its ``reset_counter`` changed or the last
one was received 1 s or more before (the source restarted its clock); a sample
whose stamp runs ahead of the last one by more than the receive times do plus
``MAX_STAMP_LEAD_S`` (0.5 s; the receive time of the last one taken as when it would have arrived on time,
:class:`StreamMark`, so a late burst after a stall of our loop locks nothing out) is rejected (``stamp``: a corrupt or spoofed stamp,
e.g. time_usec 2^63, would otherwise be accepted and then lock out every real
sample as "out of order"); an accepted
pose has its quaternion normalised with w >= 0 and every value a Python float.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple, Optional, Protocol, runtime_checkable

from nrd.core.frames import quat_normalize
from nrd.core.numeric import all_finite

__all__ = [
    "Pose",
    "PoseSource",
    "MessagePoseSource",
    "PoseSink",
    "StreamMark",
    "next_mark",
    "check_pose",
    "ACCEPTED",
    "REJECT_REASONS",
    "MAX_POS_M",
    "MAX_VEL_MPS",
    "MAX_OMEGA_RADPS",
    "QUAT_NORM_TOL",
    "REORDER_HOLD_S",
    "MAX_STAMP_LEAD_S",
]

MAX_POS_M = 1e5
MAX_VEL_MPS = 1e3
MAX_OMEGA_RADPS = 1e3
QUAT_NORM_TOL = 0.1
#: a stream silent this long may restart its clock (autopilot reboot): an older stamp is accepted again
REORDER_HOLD_S = 1.0
#: a stamp may run ahead of the receive clock by at most this much between two samples of one stream (s)
MAX_STAMP_LEAD_S = 0.5

#: the verdict of :func:`check_pose` for a pose that passed
ACCEPTED = "accepted"
#: the verdicts of a rejected pose: the name of the state cache's counter for each
REJECT_REASONS = ("pose_rejected_nonfinite", "pose_rejected_shape", "pose_rejected_quat", "pose_rejected_range",
                  "pose_out_of_order", "pose_rejected_stamp")

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class Pose:
    """One pose sample: NED position/velocity, body FRD -> NED attitude, FRD body rates."""

    t_recv: float  #: receive time, the daemon's injected clock (s)
    t_sample_s: float  #: the source's own stamp (s); PX4: time_usec * 1e-6 or time_boot_ms * 1e-3
    pos_ned_m: Vec3
    vel_ned_mps: Vec3
    quat_wxyz: Quat  #: unit, w >= 0, rotates body FRD vectors into NED
    omega_frd_radps: Vec3
    source: str  #: the stream: 'ODOMETRY' or 'LOCAL_POSITION_NED+ATTITUDE_QUATERNION' (PX4), a mocap's body name
    reset_counter: int = 0  #: ODOMETRY.reset_counter (estimator resets); a source's clock/estimate restarts
    provider: str = ""  #: name of the PoseSource that made it ('px4', ...); '' is rejected by the cache

    @property
    def t(self) -> float:
        return self.t_recv


class StreamMark(NamedTuple):
    """The last accepted sample of one stream, for the reorder and stamp rules.

    ``t_recv_on_time``: the earliest receive time consistent with the stream's own clock, min(t_recv, the last
    mark's on-time receive + the stamp's advance) (:func:`next_mark`).  The stamp rule measures a lead against it,
    so a burst of samples delivered late (our loop stalled while the kernel queued them) does not make every fresh
    sample after it look "ahead" by the stall and lock the stream out; NaN: use ``t_recv``."""

    t_sample_s: float
    t_recv: float
    reset_counter: int
    t_recv_on_time: float = math.nan


def next_mark(pose: "Pose", last: Optional[StreamMark]) -> StreamMark:
    """The stream's mark after accepting ``pose`` (see :class:`StreamMark`).  Pure."""
    on_time = pose.t_recv
    if last is not None and int(pose.reset_counter) == last[2]:
        ref = last.t_recv_on_time if math.isfinite(last.t_recv_on_time) else last.t_recv
        on_time = min(pose.t_recv, ref + max(pose.t_sample_s - last.t_sample_s, 0.0))
    return StreamMark(pose.t_sample_s, pose.t_recv, int(pose.reset_counter), on_time)


def _vec(values: Any, n: int) -> Optional[tuple]:
    try:
        if len(values) != n:
            return None
    except TypeError:
        return None
    return tuple(values)


def check_pose(pose: Pose, last: Optional[StreamMark] = None) -> tuple[Optional[Pose], str]:
    """Apply the accept rules (module docstring) to ``pose``, given the last accepted sample of its stream.

    Returns ``(normalised pose, ACCEPTED)`` or ``(None, reason)`` with ``reason`` one of
    :data:`REJECT_REASONS`.  Pure.
    """
    p, v, q, w = _vec(pose.pos_ned_m, 3), _vec(pose.vel_ned_mps, 3), _vec(pose.quat_wxyz, 4), _vec(
        pose.omega_frd_radps, 3)
    if p is None or v is None or q is None or w is None:
        return None, "pose_rejected_shape"
    t_recv, t_sample = pose.t_recv, pose.t_sample_s
    if not all_finite(t_recv, t_sample, *p, *v, *q, *w):
        return None, "pose_rejected_nonfinite"
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if abs(n - 1.0) > QUAT_NORM_TOL:
        return None, "pose_rejected_quat"
    if (max(abs(p[0]), abs(p[1]), abs(p[2])) > MAX_POS_M or max(abs(v[0]), abs(v[1]), abs(v[2])) > MAX_VEL_MPS
            or max(abs(w[0]), abs(w[1]), abs(w[2])) > MAX_OMEGA_RADPS):
        return None, "pose_rejected_range"
    reset = int(pose.reset_counter)
    if last is not None and reset == last[2]:
        if t_sample <= last[0] and t_recv - last[1] < REORDER_HOLD_S:
            return None, "pose_out_of_order"
        ref = last.t_recv_on_time if isinstance(last, StreamMark) and math.isfinite(last.t_recv_on_time) else last[1]
        if t_sample - last[0] > (t_recv - ref) + MAX_STAMP_LEAD_S:
            return None, "pose_rejected_stamp"
    qn = quat_normalize(q)
    out = Pose(float(t_recv), float(t_sample), (float(p[0]), float(p[1]), float(p[2])),
               (float(v[0]), float(v[1]), float(v[2])), (float(qn[0]), float(qn[1]), float(qn[2]), float(qn[3])),
               (float(w[0]), float(w[1]), float(w[2])), pose.source, reset, pose.provider)
    return out, ACCEPTED


# --------------------------------------------------------------------------- the protocols


class PoseSink(Protocol):
    """Where a source hands its poses: the state cache (:class:`nrd.telemetry.state.VehicleState`)."""

    def accept_pose(self, pose: Pose) -> bool:
        """Apply the accept rules; True if the pose was kept (as ``vehicle.pose`` if authoritative)."""


@runtime_checkable
class PoseSource(Protocol):
    """A source of poses (module docstring)."""

    name: str

    async def start(self) -> None:
        """Begin delivering poses (open the client, start the thread); idempotent."""

    async def stop(self) -> None:
        """Stop delivering and release the client; idempotent."""

    def pose_time_s(self, pose: Pose, default_latency_s: float = 0.0) -> float:
        """The daemon-clock time ``pose`` (one of this source's) describes."""


@runtime_checkable
class MessagePoseSource(PoseSource, Protocol):
    """A source fed with decoded MAVLink messages by the state cache (no task of its own)."""

    message_types: tuple[str, ...]

    def on_message(self, msg: Any, t_recv: float) -> bool:
        """Use one message from the autopilot (its type in ``message_types``); True if it changed the state."""
