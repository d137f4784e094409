"""Telemetry stream scheduling as PX4's onboard MAVLink instance does it.

Default rates per PX4 second (rec. §1, PX4_MAVLINK.md "Telemetry"); changed by
MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id, param2 interval in us
(-1 stop, 0 back to the default); HEARTBEAT and ids sitl_mock does not stream
answer FAILED (rec. §2).  MAV_CMD_GET_MESSAGE_INTERVAL (510) -> MESSAGE_INTERVAL.

Send times sit on the producer's grid as recorded: ATTITUDE and the other
attitude/IMU streams on SIH's 4 ms grid, estimator outputs (ODOMETRY,
LOCAL_POSITION_NED, ...) on the 8 ms estimator grid (100 Hz requested arrives
8 or 16 ms apart, 100 Hz on average).  Each stream keeps its nominal phase
(next due += interval), so the average rate is exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from nrd.link.mavlink_ids import MavResult

__all__ = ["DEFAULT_RATES_HZ", "MSG_IDS", "StreamScheduler"]

#: message name -> id for every stream sitl_mock can produce
MSG_IDS = {
    "HEARTBEAT": 0,
    "SYS_STATUS": 1,
    "SYSTEM_TIME": 2,
    "ATTITUDE": 30,
    "ATTITUDE_QUATERNION": 31,
    "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33,
    "RC_CHANNELS": 65,
    "VFR_HUD": 74,
    "ATTITUDE_TARGET": 83,
    "POSITION_TARGET_LOCAL_NED": 85,
    "HIGHRES_IMU": 105,
    "TIMESYNC": 111,
    "BATTERY_STATUS": 147,
    "ALTITUDE": 141,
    "EXTENDED_SYS_STATE": 245,
    "HOME_POSITION": 242,
    "ODOMETRY": 331,
}
NAME_BY_ID = {v: k for k, v in MSG_IDS.items()}

#: rec. §1 (per PX4 second), RC_CHANNELS from PX4_MAVLINK.md (only sent with an RC link)
DEFAULT_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "HIGHRES_IMU": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ODOMETRY": 30.0,
    "ALTITUDE": 10.0,
    "ATTITUDE_TARGET": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "TIMESYNC": 10.0,
    "VFR_HUD": 10.0,
    "RC_CHANNELS": 20.0,
    "EXTENDED_SYS_STATE": 5.0,
    "SYS_STATUS": 5.0,
    "SYSTEM_TIME": 1.0,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
}

#: producer grid (s) per stream
_ESTIMATOR_GRID = {"ODOMETRY", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ALTITUDE", "VFR_HUD"}
GRID_S = {name: (0.008 if name in _ESTIMATOR_GRID else 0.004) for name in MSG_IDS}


@dataclass(slots=True)
class _Stream:
    interval_s: float  # <= 0: stopped
    next_s: float


@dataclass
class StreamScheduler:
    """Which streams are due at each tick.  ``defaults`` may override DEFAULT_RATES_HZ."""

    defaults: dict = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    start_s: float = 0.0
    _streams: dict = field(default_factory=dict)
    _table: list = field(default_factory=list, repr=False, compare=False)  # (name, stream, grid), _streams' order

    def __post_init__(self):
        unknown = set(self.defaults) - set(MSG_IDS)
        if unknown:
            raise ValueError(f"unknown stream(s) {sorted(unknown)}; sitl_mock streams: {', '.join(MSG_IDS)}")
        for name, hz in self.defaults.items():
            self._streams[name] = _Stream(1.0 / hz if hz > 0 else 0.0, self.start_s)

    def set_interval(self, msg_id: int, interval_us: float, t_s: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: MAV_RESULT (HEARTBEAT and unknown ids FAILED, rec. §2)."""
        name = NAME_BY_ID.get(int(msg_id))
        if name is None or name == "HEARTBEAT" or not math.isfinite(interval_us):
            return MavResult.FAILED
        if interval_us < 0:
            interval = 0.0
        elif interval_us == 0:
            hz = self.defaults.get(name, 0.0)
            interval = 1.0 / hz if hz > 0 else 0.0
        else:
            interval = interval_us * 1e-6
        s = self._streams.get(name)
        if s is None:
            self._streams[name] = _Stream(interval, t_s)
        else:
            if s.interval_s <= 0.0 or s.next_s > t_s + interval:
                s.next_s = t_s
            s.interval_s = interval
        return MavResult.ACCEPTED

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 stopped/unknown, else the interval."""
        s = self._streams.get(NAME_BY_ID.get(int(msg_id), ""))
        if s is None or s.interval_s <= 0.0:
            return -1
        return int(round(s.interval_s * 1e6))

    def due(self, t_s: float) -> list[str]:
        """Streams to send at time t_s (call at every tick of the 4 ms grid or finer).

        A stream is due when active, ``t_s + 1e-9 >= next`` and ``t_s`` is on its producer's grid
        (``|t/grid - round(t/grid)| <= 1e-6``, decided once per grid); off every grid nothing is."""
        on_grid = {}
        for g in _GRIDS:
            x = t_s / g
            on_grid[g] = abs(x - round(x)) <= 1e-6
        if True not in on_grid.values():
            return []
        if len(self._table) != len(self._streams):
            self._table = [(name, s, GRID_S[name]) for name, s in self._streams.items()]
        out = []
        t_due = t_s + 1e-9
        for name, s, grid in self._table:
            if t_due < s.next_s or s.interval_s <= 0.0 or not on_grid[grid]:
                continue
            out.append(name)
            s.next_s += s.interval_s
            if s.next_s < t_s - s.interval_s:  # fell far behind (e.g. rate raised): resync
                s.next_s = t_s + s.interval_s
        return out


_GRIDS = tuple(sorted(set(GRID_S.values())))
