"""TIMESYNC (MAVLink message 111) clock-offset estimator: pure, times passed in.

Protocol (PX4_MAVLINK.md "TIMESYNC", PX4's timesync module):

* request: ``tc1 = 0``, ``ts1`` = the requester's time in ns;
* reply: ``tc1`` = the responder's time in ns, ``ts1`` echoed.

On a reply received at local time ``now`` (ns) the round trip is
``rtt = now - ts1`` and, assuming symmetric delays, the responder's clock read
``tc1`` at local time ``(ts1 + now) / 2``.  PX4 writes the offset as
``(ts1 + now - 2 tc1) / 2`` (local - remote); here :attr:`TimeSync.offset_s` is the
opposite sign, **remote - local**: ``tc1 - (ts1 + now) / 2``, so
``t_remote = t_local + offset_s``.  With one-way delays ``a`` (up) and ``b`` (down)
and a reply made ``p`` after arrival, the estimate is off by ``(a + p - b) / 2``:
only round trips shorter than ``max_rtt_s`` (10 ms, as PX4) are used.

Skew: the two clocks need not run at the same rate (PX4 SITL's lockstep SIH runs at 0.987-0.992x wall
time: its offset falls 8-13 ms per second), so the offset is a line, not a constant:
``offset(t) = m_new + k (t - t_new)``, with ``m_new``/``t_new`` the medians of the offsets and of the
(mid-round-trip) times of the newer half of the window, ``m_old``/``t_old`` those of the older half and the skew
``k = (m_new - m_old) / (t_new - t_old)`` (kept within +-:data:`MAX_SKEW`; 0 until both halves hold
:data:`SKEW_MIN_SAMPLES` samples ``SKEW_MIN_SPAN_S`` apart).  Two medians keep the median's robustness: each is
within ``w`` of the true line when every sample is (``w``: the worst (a - b)/2 of the module docstring), so
``|k - k_true| <= 2 w / (t_new - t_old)``.  A constant median of a 2 s window lags a 1 % skew by 10 ms (measured
on PX4 SITL: pose ages 10 ms wrong, nr-plus's latency compensation 2x worse on the horizontal circle).

Robustness: replies are matched to our own outstanding requests by ``ts1`` (a
reply to another node's request on a shared link is ignored); the offset is
fitted to the last ``window`` good samples; a good sample more than
``reset_threshold_s`` from that fit's value at its time is an outlier, and ``max_consecutive_outliers``
in a row mean the remote clock jumped (reboot): the window restarts from them.
``converged`` once ``min_samples`` good samples are in the window.  :meth:`TimeSync.restart` empties
the window at once when the caller has seen the remote clock jump by other means (the autopilot's
stamps, :mod:`nrd.telemetry.autopilot_clock`: a 0.5 s stall of PX4 SITL is in them 20 ms after it
ends, in 5 TIMESYNC outliers only 0.97 s after it).
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass
from typing import Optional

__all__ = ["TimeSync", "TimesyncSample", "ns_from_s", "MAX_RTT_S", "MAX_SKEW", "SKEW_MIN_SAMPLES",
           "SKEW_MIN_SPAN_S"]

#: PX4 uses only round trips below 10 ms (PX4_MAVLINK.md)
MAX_RTT_S = 0.010
#: the largest clock-rate difference fitted (s per s): the autopilot clock's drift bound
#: (:data:`nrd.telemetry.autopilot_clock.DRIFT_MAX`, 2 %); a faster change is a step, not a skew
MAX_SKEW = 0.02
#: samples each half of the window needs before a skew is fitted
SKEW_MIN_SAMPLES = 4
#: the least time between the two halves' median times for a skew fit, s
SKEW_MIN_SPAN_S = 0.5


def ns_from_s(t_s: float) -> int:
    """Integer nanoseconds of a time in seconds (round to nearest)."""
    return int(round(float(t_s) * 1e9))


@dataclass(frozen=True, slots=True)
class TimesyncSample:
    """One matched round trip."""

    t_local_s: float  #: when the reply arrived (local clock)
    rtt_s: float
    offset_s: float  #: remote - local of this round trip
    good: bool  #: 0 <= rtt < max_rtt_s and not an outlier


class TimeSync:
    """TIMESYNC requests, replies and the offset/RTT estimate (see module docstring)."""

    def __init__(
        self,
        *,
        max_rtt_s: float = MAX_RTT_S,
        window: int = 20,
        min_samples: int = 5,
        reset_threshold_s: float = 0.1,
        max_consecutive_outliers: int = 5,
        request_timeout_s: float = 1.0,
        answer_requests: bool = False,
    ) -> None:
        if not max_rtt_s > 0.0:
            raise ValueError(f"max_rtt_s must be > 0, got {max_rtt_s}")
        if window < 1 or not 1 <= min_samples <= window:
            raise ValueError(f"need window >= 1 and 1 <= min_samples <= window, got window={window}, "
                             f"min_samples={min_samples}")
        self.max_rtt_s = float(max_rtt_s)
        self.min_samples = int(min_samples)
        self.reset_threshold_s = float(reset_threshold_s)
        self.max_consecutive_outliers = int(max_consecutive_outliers)
        self.request_timeout_s = float(request_timeout_s)
        self.answer_requests = bool(answer_requests)
        self._offsets: deque[float] = deque(maxlen=int(window))
        self._times: deque[float] = deque(maxlen=int(window))  # mid-round-trip local times of _offsets, s
        self._fit: Optional[tuple[float, float, float]] = None  # (t_new, m_new, k) of the window (module docstring)
        self._rtts: deque[float] = deque(maxlen=int(window))
        self._rtts_all: deque[float] = deque(maxlen=int(window))
        self._outstanding: dict[int, float] = {}  # ts1 ns -> local send time s
        self._last_ts1 = -(2**63)
        self._outliers = 0
        self.last: Optional[TimesyncSample] = None
        self.counters = {
            "requests_sent": 0,
            "replies": 0,
            "good": 0,
            "rejected_rtt": 0,
            "outliers": 0,
            "unmatched": 0,
            "resets": 0,
            "restarts": 0,
            "requests_received": 0,
            "requests_answered": 0,
        }

    # ------------------------------------------------------------------ protocol

    def request(self, t_local_s: float) -> dict:
        """Fields of a TIMESYNC request sent now: ``tc1 = 0``, ``ts1`` = local ns (strictly increasing)."""
        ts1 = max(ns_from_s(t_local_s), self._last_ts1 + 1)
        self._last_ts1 = ts1
        horizon = float(t_local_s) - self.request_timeout_s
        for k in [k for k, t in self._outstanding.items() if t < horizon]:
            del self._outstanding[k]
        self._outstanding[ts1] = float(t_local_s)
        self.counters["requests_sent"] += 1
        return {"tc1": 0, "ts1": ts1}

    def on_timesync(self, tc1: int, ts1: int, t_local_s: float) -> Optional[dict]:
        """Handle a received TIMESYNC.  A reply updates the estimate (None returned); a request
        (``tc1 == 0``) returns the reply fields ``{tc1: local ns, ts1: echoed}`` if ``answer_requests``."""
        tc1, ts1 = int(tc1), int(ts1)
        if tc1 == 0:
            self.counters["requests_received"] += 1
            if not self.answer_requests:
                return None
            self.counters["requests_answered"] += 1
            return {"tc1": ns_from_s(t_local_s), "ts1": ts1}
        self.counters["replies"] += 1
        if self._outstanding.pop(ts1, None) is None:
            self.counters["unmatched"] += 1
            return None
        self.add_sample(tc1, ts1, ns_from_s(t_local_s), float(t_local_s))
        return None

    def add_sample(self, tc1_ns: int, ts1_ns: int, now_ns: int, t_local_s: Optional[float] = None) -> TimesyncSample:
        """One round trip (no request matching): the rule of the module docstring."""
        rtt_s = (now_ns - ts1_ns) * 1e-9
        offset_s = (2 * tc1_ns - ts1_ns - now_ns) * 0.5e-9
        t = now_ns * 1e-9 if t_local_s is None else t_local_s
        t_mid = t - 0.5 * rtt_s  # the local time the remote clock read tc1 at (symmetric delays)
        c = self.counters
        good = 0.0 <= rtt_s < self.max_rtt_s
        if rtt_s >= 0.0:
            self._rtts_all.append(rtt_s)
        if not good:
            c["rejected_rtt"] += 1
        elif len(self._offsets) >= self.min_samples and abs(offset_s - self.offset_at(t_mid)) > self.reset_threshold_s:
            good = False
            c["outliers"] += 1
            self._outliers += 1
            if self._outliers >= self.max_consecutive_outliers:
                self._clear()
                self._outliers = 0
                c["resets"] += 1
                good = True
        else:
            self._outliers = 0
        if good:
            self._offsets.append(offset_s)
            self._times.append(t_mid)
            self._rtts.append(rtt_s)
            self._refit()
            c["good"] += 1
        self.last = TimesyncSample(t, rtt_s, offset_s, good)
        return self.last

    def restart(self) -> None:
        """The remote clock jumped (the caller saw it in the autopilot's stamps): every sample so far measured
        another offset or round trip, so the window starts again (unconverged until ``min_samples`` new ones;
        :func:`pose_time_s` meanwhile maps by the receive time).  Outstanding requests stay matchable."""
        self._clear()
        self._rtts_all.clear()
        self._outliers = 0
        self.counters["restarts"] += 1

    def _clear(self) -> None:
        self._offsets.clear()
        self._times.clear()
        self._rtts.clear()
        self._fit = None

    def _refit(self) -> None:
        """The window's line (module docstring "Skew"): medians of its two halves (the newer one holding the odd
        sample), their slope within +-MAX_SKEW; a constant (k = 0) until both halves are big and far enough apart."""
        offs, times = list(self._offsets), list(self._times)
        half = len(offs) // 2
        t_new, m_new = statistics.median(times[half:]), statistics.median(offs[half:])
        k = 0.0
        if half >= SKEW_MIN_SAMPLES:
            t_old, m_old = statistics.median(times[:half]), statistics.median(offs[:half])
            if t_new - t_old >= SKEW_MIN_SPAN_S:
                k = min(max((m_new - m_old) / (t_new - t_old), -MAX_SKEW), MAX_SKEW)
        self._fit = (t_new, m_new, k)

    # ------------------------------------------------------------------ estimate

    @property
    def offset_s(self) -> Optional[float]:
        """Remote - local offset at the newest good sample's time, from the window's line (module docstring;
        the median of the recent good samples while no skew is fitted); None before the first."""
        return self.offset_at(self._times[-1]) if self._times else None

    def offset_at(self, t_local_s: float) -> float:
        """Remote - local offset at local time ``t_local_s``: ``m_new + k (t - t_new)`` (module docstring)."""
        if self._fit is None:
            raise RuntimeError("TIMESYNC has no good sample yet")
        t_new, m_new, k = self._fit
        return m_new + k * (float(t_local_s) - t_new)

    @property
    def skew(self) -> float:
        """The fitted rate of the offset (s per s): the remote clock's rate minus 1 (0 while not fitted)."""
        return self._fit[2] if self._fit is not None else 0.0

    @property
    def rtt_s(self) -> Optional[float]:
        """Median round-trip time of the recent good samples (None before the first)."""
        return statistics.median(self._rtts) if self._rtts else None

    @property
    def link_rtt_s(self) -> Optional[float]:
        """Median round-trip time of every recent matched reply, also those too slow for the offset
        (a link latency estimate, e.g. for latency compensation); None before the first."""
        return statistics.median(self._rtts_all) if self._rtts_all else None

    @property
    def last_rtt_s(self) -> Optional[float]:
        """RTT of the last matched reply, good or not."""
        return None if self.last is None else self.last.rtt_s

    @property
    def n_samples(self) -> int:
        return len(self._offsets)

    @property
    def converged(self) -> bool:
        return len(self._offsets) >= self.min_samples

    def remote_from_local(self, t_local_s: float) -> float:
        """Autopilot time of a local time (needs an estimate): ``t + offset(t)``."""
        return float(t_local_s) + self.offset_at(t_local_s)

    def local_from_remote(self, t_remote_s: float) -> float:
        """Local time of an autopilot timestamp (e.g. Pose.t_sample_s), for sample-age measurements: the ``t``
        with ``t + offset(t) = t_remote``, i.e. ``(t_remote - m_new + k t_new) / (1 + k)``."""
        if self._fit is None:
            raise RuntimeError("TIMESYNC has no good sample yet")
        t_new, m_new, k = self._fit
        return (float(t_remote_s) - m_new + k * t_new) / (1.0 + k)



def pose_time_s(pose, timesync: Optional["TimeSync"], default_one_way_s: float = 0.0) -> float:
    """The local-clock time a pose describes.

    The autopilot's stamp mapped by the TIMESYNC offset once it has converged;
    before that, the receive time minus the one-way link latency (half the
    median TIMESYNC round trip, :attr:`TimeSync.link_rtt_s`, or
    ``default_one_way_s`` with no reply yet).  Never later than the receive time.

    This is the PX4 pose source's clock mapping (:mod:`nrd.pose.px4_odometry`); for a
    pose of whichever source is configured use ``VehicleState.pose_time_s(pose)``.
    """
    if timesync is not None and timesync.converged:
        return min(timesync.local_from_remote(pose.t_sample_s), pose.t_recv)
    return pose.t_recv - one_way_latency_s(timesync, default_one_way_s)


def one_way_latency_s(timesync: Optional["TimeSync"], default_s: float = 0.0) -> float:
    """Half the median TIMESYNC round trip (symmetric link), or ``default_s`` before the first reply."""
    rtt = timesync.link_rtt_s if timesync is not None else None
    return 0.5 * rtt if rtt is not None else float(default_s)
