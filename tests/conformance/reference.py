"""Ground truth from the PX4 SITL recordings, derived from the data at test time.

The recordings live in the repository, ``tests/data/px4_reference`` (override:
``$NRD_PX4_REFERENCE``): ``tlogs/*.tlog.xz`` (xz-compressed; plain ``.tlog`` and
``.tlog.gz`` are read too, decompressed transparently and cached per process;
every frame of one PX4 run: 8-byte big-endian UNIX microseconds,
low two bits = link, 0 from PX4 / 1 sent by the companion, then one raw MAVLink 2
frame) and ``events.json`` (the recorder's labelled log: scenario labels, its own
measurements).  Frames are decoded by pymavlink's parser only: the
``development`` dialect (common.xml plus CURRENT_MODE 436 and GNSS_INTEGRITY 441,
which PX4 sends and pymavlink 2.4.50's ``common`` lacks; every common message is
identical).  Ids in neither (8, 290, 291, 380, 410, 411, 514) are counted, not decoded.

Numbers (times, rates, codes) come from the tlogs; events.json is used only for
the scenario *labels* (matched by wall time to the frame they describe) and as a
second, independent derivation the tests compare against.  Missing data is an
error, never a skip: every function raises :class:`ReferenceDataMissing` naming
the file it looked for and how to restore it.

Clocks: ``t_wall`` is the tlog stamp (companion receive/send time, UNIX s);
``t_px4`` is PX4 boot time (s), mapped by :class:`PX4Clock`.  All durations in the
returned facts are PX4 seconds (sitl_mock's clock) unless a key says ``_wall``.
"""

from __future__ import annotations

import bisect
import functools
import gzip
import json
import lzma
import math
import os
import struct
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

try:  # superset of common: decodes CURRENT_MODE (436) that PX4 streams
    from pymavlink.dialects.v20 import development as mavlink_dialect
except ImportError:  # pragma: no cover - older pymavlink
    from pymavlink.dialects.v20 import common as mavlink_dialect

from nrd.core.frames import GRAVITY_MPS2

from .companion import px4_mode_name

__all__ = [
    "DEFAULT_DATA_DIR",
    "ENV_DATA",
    "TOLERANCES",
    "Frame",
    "PX4Clock",
    "Recording",
    "ReferenceDataMissing",
    "ack_results",
    "auto_disarm_preflight",
    "data_dir",
    "disarm_in_air",
    "events",
    "failsafe_timing",
    "fopdt_fit",
    "frame_totals",
    "heartbeat_fields",
    "hover_thrust",
    "land_timing",
    "message_interval_effects",
    "missing_reason",
    "mode_timeline",
    "offboard_entry",
    "parameters",
    "px4_frames",
    "rate_step_response",
    "recording",
    "recording_for",
    "recordings",
    "request_replies",
    "scenario_matches",
    "statustexts",
    "step_metrics",
    "stream_rates",
    "stream_rates_idle",
    "stream_stamp_intervals_idle",
    "timesync_replies",
    "tlog_bytes",
    "tlog_paths",
    "valid_rate_setpoint",
    "within",
    "xcorr_lag",
]

ENV_DATA = "NRD_PX4_REFERENCE"
_REPO = Path(__file__).resolve().parents[2]
#: The recordings committed with the tests (README.md, events.json, tlogs/*.tlog.xz).
DEFAULT_DATA_DIR = _REPO / "tests" / "data" / "px4_reference"
#: Accepted encodings of a data file, plain first (it wins when several exist).
_SUFFIXES = ("", ".xz", ".gz")

#: Tolerance policy for comparing sitl_mock with these facts (README.md explains it).
#: Discrete facts (ACK codes, texts incl. TAB and chunking, mode / landed_state
#: sequences, HEARTBEAT fields) are compared exactly; a number passes when
#: |mock - reference| <= abs + rel * |reference| (see ``within``).  The reference
#: is the recorded value, not the PX4 parameter behind it (e.g. the preflight
#: auto-disarm came 11.0 s after arming with COM_DISARM_PRFLT = 10).
TOLERANCES: dict[str, dict[str, float]] = {
    "stream_rate_hz": {"abs": 0.0, "rel": 0.03},  # recorded within 0.3 % of nominal
    "ack_latency_s": {"abs": 0.01, "rel": 0.0},  # recorded 1.4-15 ms
    "parameter_timing_s": {"abs": 0.1, "rel": 0.0},  # failsafe 1.02-1.09 s, disarm 2.004 s, 11.02 s
    "mode_change_latency_s": {"abs": 0.05, "rel": 0.0},  # CURRENT_MODE 0.10-0.11 s after the trigger
    "landed_state_s": {"abs": 0.2, "rel": 0.0},  # EXTENDED_SYS_STATE is 5 Hz
    "heartbeat_latency_s": {"abs": 1.05, "rel": 0.0},  # 1 Hz HEARTBEAT phase
    "rate_lag_s": {"abs": 0.015, "rel": 0.0},  # recorded 77-80 ms
    "rate_time_constant_s": {"abs": 0.0, "rel": 0.25},  # tau, rise/fall t10..t90
    "rate_overshoot": {"abs": 0.05, "rel": 0.0},  # fraction of the step (recorded 0.07-0.09)
    "hover_thrust": {"abs": 0.005, "rel": 0.0},  # recorded 0.4902; SIH m g / T_max 0.4903
    "descent_speed_mps": {"abs": 0.0, "rel": 0.15},
    "event_time_s": {"abs": 0.0, "rel": 0.2},  # touchdown, impact, landing detected
}


def within(kind: str, value: float, reference: float) -> bool:
    """|value - reference| <= abs + rel * |reference| with TOLERANCES[kind]."""
    tol = TOLERANCES[kind]
    return abs(value - reference) <= tol["abs"] + tol["rel"] * abs(reference)


# --------------------------------------------------------------------------- data


def data_dir() -> Path:
    """$NRD_PX4_REFERENCE, else tests/data/px4_reference in this repository."""
    env = os.environ.get(ENV_DATA)
    return Path(env).expanduser() if env else DEFAULT_DATA_DIR


class ReferenceDataMissing(FileNotFoundError):
    """A PX4 reference file is not where the tests look for it (a test error, not a skip)."""


def _restore_hint() -> str:
    if os.environ.get(ENV_DATA):
        return (f"${ENV_DATA} is set to {os.environ[ENV_DATA]!r}: point it at a directory with "
                f"events.json and tlogs/*.tlog[.xz|.gz], or unset it to use {DEFAULT_DATA_DIR}")
    return ("the recordings are committed in tests/data/px4_reference: restore them with "
            "`git restore --source=HEAD -- tests/data/px4_reference` (see tests/conformance/README.md), "
            f"or set ${ENV_DATA} to a copy")


def _missing(what: str) -> ReferenceDataMissing:
    return ReferenceDataMissing(f"PX4 reference data not found: {what}; {_restore_hint()}")


def _find(path: Path) -> Path | None:
    """``path`` itself, else ``path.xz``, else ``path.gz`` (None if none exists)."""
    for suffix in _SUFFIXES:
        p = path.with_name(path.name + suffix)
        if p.is_file():
            return p
    return None


def tlog_paths() -> dict[str, Path]:
    """Every tlog in data_dir()/tlogs by stem: ``<stem>.tlog``, else ``.tlog.xz``, else ``.tlog.gz``."""
    d = data_dir() / "tlogs"
    found: dict[str, Path] = {}
    for suffix in reversed(_SUFFIXES):  # plain last, so it wins
        for p in d.glob(f"*.tlog{suffix}"):
            found[p.name[: len(p.name) - len(suffix) - len(".tlog")]] = p
    return dict(sorted(found.items()))


def missing_reason() -> str | None:
    """What is missing from the data directory, with how to restore it (None if complete)."""
    d = data_dir()
    if _find(d / "events.json") is None:
        return str(_missing(f"{d / 'events.json'}[.xz|.gz]"))
    if not tlog_paths():
        return str(_missing(f"no {d / 'tlogs'}/*.tlog[.xz|.gz]"))
    return None


def _check() -> None:
    reason = missing_reason()
    if reason:
        raise ReferenceDataMissing(reason)


@functools.lru_cache(maxsize=None)
def _read(path: str) -> bytes:
    """File contents, xz / gzip decompressed by suffix (cached: several tests read each tlog)."""
    p = Path(path)
    if not p.is_file():
        raise _missing(str(p))
    data = p.read_bytes()
    if p.suffix == ".xz":
        return lzma.decompress(data)
    if p.suffix == ".gz":
        return gzip.decompress(data)
    return data


def tlog_bytes(stem: str) -> bytes:
    """The raw bytes of ``tlogs/<stem>.tlog`` (decompressed; cached per process)."""
    path = tlog_paths().get(stem)
    if path is None:
        raise _missing(f"{data_dir() / 'tlogs' / stem}.tlog[.xz|.gz]")
    return _read(str(path.resolve()))


@functools.lru_cache(maxsize=None)
def events() -> tuple[dict, ...]:
    """events.json: the recorder's labelled log (scenario labels, its measurements)."""
    _check()
    return tuple(json.loads(_read(str(_find(data_dir() / "events.json").resolve())).decode("utf-8")))


def _stem_of_group(group: str) -> str:
    """'G4_s05_s06_s07_...' -> tlog stem 's05_s06_s07_...' (events.json naming)."""
    return group.split("_", 1)[1]


def scenario_matches(label: str, scenario: str) -> bool:
    """'7' matches '7', '7a', '7b'; '4' matches '4-recover'; '1' does not match '10'."""
    label, scenario = str(label), str(scenario)
    return label == scenario or (
        label.startswith(scenario) and not label[len(scenario)].isdigit()
    )


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True, slots=True)
class Frame:
    """One tlog record: companion wall time, PX4 boot time, direction, decoded message."""

    t_wall: float
    t_px4: float
    sent: bool
    name: str
    msg: Any


def _stamp_s(msg) -> float | None:
    """PX4 sample stamp (boot s) of a PX4 message, from time_boot_ms (boot clock)."""
    ms = getattr(msg, "time_boot_ms", None)
    return None if ms is None else ms * 1e-3


class PX4Clock:
    """Companion wall time -> PX4 boot time.

    Anchors are PX4's own TIMESYNC requests (tc1 = 0, ts1 = PX4 boot ns when sent;
    the link's round trip is ~0.1 ms, so arrival ~= send).  Between anchors the
    map is linear.  Across a SITL lockstep stall (wall gap > 2x the PX4 gap +
    50 ms, README s.4) PX4 time is the newest PX4 sample stamp (time_boot_ms)
    received so far, clipped to the anchors.  Outside the anchors: the median
    PX4/wall rate (0.991).
    """

    def __init__(self, anchor_wall, anchor_px4, stamp_wall, stamp_px4):
        self.w = np.asarray(anchor_wall, float)
        self.p = np.asarray(anchor_px4, float)
        if self.w.size < 2:
            raise ValueError("PX4Clock needs at least two TIMESYNC anchors")
        dw, dp = np.diff(self.w), np.diff(self.p)
        self.stalled = dw > 2.0 * dp + 0.05
        self.rate = float(np.median(dp[~self.stalled] / dw[~self.stalled]))
        order = np.argsort(stamp_wall, kind="stable")
        self._sw = np.asarray(stamp_wall, float)[order]
        self._sp = np.maximum.accumulate(np.asarray(stamp_px4, float)[order]) if len(order) else np.zeros(0)
        self.stalls = [(float(self.w[i]), float(self.w[i + 1])) for i in np.flatnonzero(self.stalled)]

    def __call__(self, t_wall):
        t = np.asarray(t_wall, float)
        out = np.interp(t, self.w, self.p)
        before, after = t < self.w[0], t > self.w[-1]
        out = np.where(before, self.p[0] - (self.w[0] - t) * self.rate, out)
        out = np.where(after, self.p[-1] + (t - self.w[-1]) * self.rate, out)
        if self.stalled.any():
            i = np.clip(np.searchsorted(self.w, t, side="right") - 1, 0, self.w.size - 2)
            in_stall = self.stalled[i] & ~before & ~after
            if in_stall.any() and self._sw.size:
                k = np.searchsorted(self._sw, t[in_stall], side="right") - 1
                lb = np.where(k >= 0, self._sp[np.maximum(k, 0)], -np.inf)
                j = i[in_stall]
                out[in_stall] = np.clip(lb, self.p[j], self.p[j + 1])
        return float(out) if np.ndim(out) == 0 else out


class Recording:
    """One tlog (one PX4 run), decoded with pymavlink's parser.

    ``frames`` in file order; ``select(name, sent=...)`` by message name.  Counts:
    ``n_frames``, ``n_from_px4``, ``n_sent``, ``n_bad`` (BAD_DATA), ``unknown``
    ({msg id: n} for ids the dialect does not know), ``monotonic``.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        name = self.path.name
        for suffix in (".xz", ".gz"):
            name = name.removesuffix(suffix)
        self.stem = name.removesuffix(".tlog")
        data = _read(str(self.path.resolve()))
        mav = mavlink_dialect.MAVLink(None)
        mav.robust_parsing = True
        raw: list[tuple[float, bool, Any]] = []
        i, n = 0, len(data)
        self.n_bad, self.unknown = 0, Counter()
        while i + 8 <= n:
            stamp = int.from_bytes(data[i : i + 8], "big")
            i += 8
            msg = None
            while msg is None and i < n:  # the parser says how many bytes it needs
                k = mav.bytes_needed()
                msg = mav.parse_char(data[i : i + k])
                i += k
            if msg is None:
                break
            name = msg.get_type()
            if name == "BAD_DATA":
                self.n_bad += 1
            elif name.startswith("UNKNOWN_"):
                self.unknown[int(name[8:])] += 1
            raw.append(((stamp & ~3) * 1e-6, (stamp & 3) == 1, msg))
        self.n_frames = len(raw)
        self.n_sent = sum(1 for r in raw if r[1])
        self.n_from_px4 = self.n_frames - self.n_sent
        walls = np.array([r[0] for r in raw])
        self.monotonic = bool(np.all(np.diff(walls) >= 0))
        aw, ap, sw, sp = [], [], [], []
        for t, sent, msg in raw:
            if sent:
                continue
            name = msg.get_type()
            if name == "TIMESYNC" and msg.tc1 == 0 and msg.get_srcSystem() != 255:
                aw.append(t)
                ap.append(msg.ts1 * 1e-9)
            elif name in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):
                sw.append(t)
                sp.append(msg.time_boot_ms * 1e-3)
        self.clock = PX4Clock(aw, ap, sw, sp)
        px4 = self.clock(walls)
        self.frames = tuple(
            Frame(t, float(p), sent, msg.get_type(), msg) for (t, sent, msg), p in zip(raw, px4)
        )
        self._index: dict[tuple[str, bool], list[Frame]] = {}
        for fr in self.frames:
            self._index.setdefault((fr.name, fr.sent), []).append(fr)
        self._walls = {k: [f.t_wall for f in v] for k, v in self._index.items()}

    def select(self, name: str, *, sent: bool = False, t0: float | None = None,
               t1: float | None = None) -> list[Frame]:
        """Frames of one message name and direction with t0 <= t_wall < t1."""
        frames = self._index.get((name, sent), [])
        walls = self._walls.get((name, sent), [])
        a = 0 if t0 is None else bisect.bisect_left(walls, t0)
        b = len(frames) if t1 is None else bisect.bisect_left(walls, t1)
        return frames[a:b]

    def first(self, name: str, t0: float, predicate: Callable[[Any], bool] | None = None,
              *, sent: bool = False, t1: float | None = None) -> Frame | None:
        """First frame of ``name`` at or after wall time t0 (and before t1) matching predicate."""
        for fr in self.select(name, sent=sent, t0=t0, t1=t1):
            if predicate is None or predicate(fr.msg):
                return fr
        return None

    def last(self, name: str, t1: float, predicate: Callable[[Any], bool] | None = None,
             *, sent: bool = False) -> Frame | None:
        """Last frame of ``name`` strictly before wall time t1 matching predicate."""
        for fr in reversed(self.select(name, sent=sent, t1=t1)):
            if predicate is None or predicate(fr.msg):
                return fr
        return None

    @property
    def group(self) -> str:
        """'G1'..'G6', from events.json."""
        for e in events():
            if _stem_of_group(e["group"]) == self.stem:
                return e["group"].split("_", 1)[0]
        return "?"

    def events(self) -> list[dict]:
        """events.json entries of this PX4 run."""
        return [e for e in events() if _stem_of_group(e["group"]) == self.stem]

    def label_near(self, t_wall: float, kinds: Iterable[str], tol_s: float = 0.05,
                   predicate: Callable[[dict], bool] | None = None) -> str | None:
        """Scenario label of the events.json entry of ``kinds`` closest to t_wall (within tol)."""
        best, label = tol_s, None
        kinds = set(kinds)
        for e in self.events():
            if e["kind"] in kinds and (predicate is None or predicate(e)):
                d = abs(e["wall_unix"] - t_wall)
                if d <= best:
                    best, label = d, e["scenario"]
        return label

    def label_after(self, t_wall: float) -> str | None:
        """Label of the first events.json entry logged at or after t_wall (phase labels)."""
        for e in self.events():
            if e["wall_unix"] >= t_wall and e["kind"] not in ("summary",):
                return e["scenario"]
        return None


@functools.lru_cache(maxsize=None)
def recording(stem: str) -> Recording:
    """The decoded tlog ``tlogs/<stem>.tlog[.xz|.gz]`` (cached for the session)."""
    _check()
    path = tlog_paths().get(stem)
    if path is None:
        raise _missing(f"{data_dir() / 'tlogs' / stem}.tlog[.xz|.gz]")
    return Recording(path)


def recordings() -> dict[str, Recording]:
    """Every tlog in the data directory, by stem."""
    _check()
    return {stem: recording(stem) for stem in tlog_paths()}


def px4_frames(stem: str, t0_px4: float = -math.inf, t1_px4: float = math.inf) -> list[tuple[float, bytes]]:
    """The raw frames PX4 sent in one run, as (PX4 time, bytes): a replay source for the harness."""
    return [(f.t_px4, bytes(f.msg.get_msgbuf())) for f in recording(stem).frames
            if not f.sent and t0_px4 <= f.t_px4 < t1_px4]


def recording_for(scenario: str) -> Recording:
    """The PX4 run that holds a scenario label ('1'..'11', '7b', '9d', ...), via events.json."""
    for e in events():
        if scenario_matches(e["scenario"], scenario):
            return recording(_stem_of_group(e["group"]))
    raise KeyError(f"no scenario {scenario!r} in events.json")


# --------------------------------------------------------------------------- helpers

_FAILSAFE_TEXT = "Failsafe activated"


def _px4(rec: Recording, t_wall: float) -> float:
    return float(rec.clock(t_wall))


def _is_px4_heartbeat(msg) -> bool:
    """HEARTBEAT of the autopilot (PX4 is sys 1 / comp 1; the companion is 255)."""
    return msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1


def _armed(hb) -> bool:
    return bool(hb.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED


def valid_rate_setpoint(msg) -> bool:
    """SET_ATTITUDE_TARGET that PX4 accepts as a setpoint and offboard signal.

    PX4 mavlink_receiver: the attitude path if attitude is not ignored (bit 128
    clear), the rate path only if both roll and pitch rate bits (1, 2) are clear;
    anything else (e.g. type_mask 130) is dropped (README s.9).
    """
    tm = msg.type_mask
    return (tm & 128) == 0 or (tm & 3) == 0


def _state_at(rec: Recording, t_wall: float) -> dict:
    """Mode/armed/landed state from the last PX4 HEARTBEAT, CURRENT_MODE, EXTENDED_SYS_STATE before t_wall."""
    hb = rec.last("HEARTBEAT", t_wall, _is_px4_heartbeat)
    cm = rec.last("CURRENT_MODE", t_wall)
    ex = rec.last("EXTENDED_SYS_STATE", t_wall)
    return {
        "mode": px4_mode_name(hb.msg.custom_mode) if hb else None,
        "armed": _armed(hb.msg) if hb else None,
        "base_mode": hb.msg.base_mode if hb else None,
        "system_status": hb.msg.system_status if hb else None,
        "current_mode": px4_mode_name(cm.msg.custom_mode) if cm else None,
        "landed_state": ex.msg.landed_state if ex else None,
    }


def _texts_between(rec: Recording, t0: float, t1: float) -> list[Frame]:
    return rec.select("STATUSTEXT", t0=t0, t1=t1)


def _first_text(rec: Recording, t0: float, startswith: str, t1: float | None = None) -> Frame | None:
    return rec.first("STATUSTEXT", t0, lambda m: m.text.startswith(startswith), t1=t1)


def _dt(fr: Frame | None, t_px4: float) -> float | None:
    return None if fr is None else fr.t_px4 - t_px4


def _heartbeats_px4(rec: Recording, t0=None, t1=None) -> list[Frame]:
    return [f for f in rec.select("HEARTBEAT", t0=t0, t1=t1) if _is_px4_heartbeat(f.msg)]


# --------------------------------------------------------------------------- counts, rates


def frame_totals() -> dict:
    """Frame counts over every tlog: frames, from_px4, sent, bad, unknown ids, monotonic.

    Reads: tlogs/*.tlog (all).  README: 145 289 frames, 130 378 from PX4, 14 911 sent, 0 bad.
    """
    recs = recordings()
    per = {
        s: {"frames": r.n_frames, "from_px4": r.n_from_px4, "sent": r.n_sent, "bad": r.n_bad,
            "unknown": dict(r.unknown), "monotonic": r.monotonic, "stalls_wall": r.clock.stalls}
        for s, r in recs.items()
    }
    unknown: Counter = Counter()
    for r in recs.values():
        unknown.update(r.unknown)
    return {
        "frames": sum(p["frames"] for p in per.values()),
        "from_px4": sum(p["from_px4"] for p in per.values()),
        "sent": sum(p["sent"] for p in per.values()),
        "bad": sum(p["bad"] for p in per.values()),
        "unknown": dict(unknown),
        "monotonic": all(p["monotonic"] for p in per.values()),
        "per_file": per,
    }


def stream_rates(rec: Recording, t0_wall: float, t1_wall: float, *, sent: bool = False) -> dict[str, float]:
    """Messages per PX4 second in a wall window: count / (t_px4(t1) - t_px4(t0)).

    Same formula applies to a sitl_mock run (its clock is PX4 time).
    """
    span = _px4(rec, t1_wall) - _px4(rec, t0_wall)
    counts = Counter(f.name for f in rec.frames if f.sent == sent and t0_wall <= f.t_wall < t1_wall)
    return {k: v / span for k, v in sorted(counts.items())}


def _idle_window() -> tuple[Recording, float, float]:
    """G1: the 10 s before the companion's first COMMAND_LONG (it sent only HEARTBEATs before)."""
    rec = recording_for("1")
    first_cmd = rec.select("COMMAND_LONG", sent=True)[0]
    return rec, first_cmd.t_wall - 10.0, first_cmd.t_wall


@functools.lru_cache(maxsize=None)
def stream_rates_idle() -> dict[str, float]:
    """Default stream rates (Hz, PX4 time) while idle and disarmed, {msg name: hz}.

    Reads: the G1 tlog (scenario 1), the 10 s before the companion's first COMMAND_LONG.
    Ids the dialect lacks appear as 'UNKNOWN_<id>' (290 ESC_INFO, 291 ESC_STATUS, ...).
    """
    rec, t0, t1 = _idle_window()
    return stream_rates(rec, t0, t1)


@functools.lru_cache(maxsize=None)
def stream_stamp_intervals_idle() -> dict[str, dict[int, int]]:
    """PX4 stamp (time_boot_ms) intervals in the idle window: {msg name: {interval ms: count}}.

    Reads: G1 tlog, same window as stream_rates_idle.  Shows the 4 ms SIH grid
    (ATTITUDE 8/12 ms, ODOMETRY-like 24/32/40 ms).
    """
    rec, t0, t1 = _idle_window()
    out: dict[str, dict[int, int]] = {}
    names = {f.name for f in rec.frames if not f.sent and t0 <= f.t_wall < t1}
    for name in sorted(names):
        st = [_stamp_s(f.msg) for f in rec.select(name, t0=t0, t1=t1)]
        st = [s for s in st if s is not None]
        if len(st) > 2:
            out[name] = dict(sorted(Counter(int(round(d * 1e3)) for d in np.diff(st)).items()))
    return out


# --------------------------------------------------------------------------- commands


@functools.lru_cache(maxsize=None)
def ack_results() -> tuple[dict, ...]:
    """Every companion COMMAND_LONG paired with PX4's COMMAND_ACK.

    Reads: all tlogs (sent COMMAND_LONG, received COMMAND_ACK with the same command
    before the companion's next COMMAND_LONG); scenario label and the recorder's
    label text from the events.json 'command' entry at the same wall time.
    Keys: scenario, label, stem, command, params (7), target (sys, comp),
    t_px4, t_wall, result (None = no ACK), latency_s (PX4 clock), latency_wall_s,
    n_acks, ack_target (sys, comp).
    """
    out = []
    for stem, rec in recordings().items():
        cmds = rec.select("COMMAND_LONG", sent=True)
        evs = [e for e in rec.events() if e["kind"] == "command"]
        for i, c in enumerate(cmds):
            m = c.msg
            t_next = cmds[i + 1].t_wall if i + 1 < len(cmds) else None
            acks = [a for a in rec.select("COMMAND_ACK", t0=c.t_wall, t1=t_next) if a.msg.command == m.command]
            ev = min(
                (e for e in evs if e["sent"]["command"] == m.command and abs(e["wall_unix"] - c.t_wall) < 0.05),
                key=lambda e: abs(e["wall_unix"] - c.t_wall), default=None,
            )
            a = acks[0] if acks else None
            out.append({
                "scenario": ev["scenario"] if ev else None,
                "label": ev["sent"].get("label") if ev else None,
                "stem": stem,
                "command": m.command,
                "params": (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7),
                "target": (m.target_system, m.target_component),
                "t_px4": c.t_px4,
                "t_wall": c.t_wall,
                "result": a.msg.result if a else None,
                "latency_s": a.t_px4 - c.t_px4 if a else None,
                "latency_wall_s": a.t_wall - c.t_wall if a else None,
                "n_acks": len(acks),
                "ack_target": (a.msg.target_system, a.msg.target_component) if a else None,
            })
    return tuple(out)


def _acks(scenario: str | None = None, command: int | None = None) -> list[dict]:
    return [a for a in ack_results()
            if (scenario is None or (a["scenario"] is not None and scenario_matches(a["scenario"], scenario)))
            and (command is None or a["command"] == command)]


def _interval_rate(frames: Sequence[Frame]) -> float:
    """(n - 1) / (t_last - t_first) in PX4 time; 0 for fewer than two frames."""
    if len(frames) < 2:
        return 0.0
    return (len(frames) - 1) / (frames[-1].t_px4 - frames[0].t_px4)


@functools.lru_cache(maxsize=None)
def message_interval_effects() -> tuple[dict, ...]:
    """SET_MESSAGE_INTERVAL (511) in scenario 2 (G1): ACK and the rate that followed.

    For each 511: msg_id, msg_name, interval_us, result, latency_s, and hz_after =
    (n - 1) / span (PX4 time) of that message from 0.5 s after the command to the
    next companion COMMAND_LONG sent >= 1 s later (the first three are a burst).
    """
    rec = recording_for("2")
    all_cmds = rec.select("COMMAND_LONG", sent=True)
    out = []
    for a in _acks("2", command=511):
        nxt = [c.t_wall for c in all_cmds if c.t_wall > a["t_wall"] + 1.0]
        t1 = nxt[0] if nxt else a["t_wall"] + 3.0
        msg_id = int(a["params"][0])
        cls = mavlink_dialect.mavlink_map.get(msg_id)
        name = cls.msgname if cls else None
        hz = _interval_rate(rec.select(name, t0=a["t_wall"] + 0.5, t1=t1)) if name else None
        out.append({"msg_id": msg_id, "msg_name": name, "interval_us": a["params"][1],
                    "result": a["result"], "latency_s": a["latency_s"], "hz_after": hz,
                    "window_s": _px4(rec, t1) - _px4(rec, a["t_wall"] + 0.5)})
    return tuple(out)


@functools.lru_cache(maxsize=None)
def request_replies() -> tuple[dict, ...]:
    """GET_MESSAGE_INTERVAL (510) and REQUEST_MESSAGE (512): the reply message, if any.

    Reads: G1 (scenario 2) and G6 (9a: wrong targets 42/1 and 1/99, broadcast 0/0).
    Keys: scenario, command, target, param1, result, reply (message name within
    2 s, None if none), reply_s, fields (MESSAGE_INTERVAL: message_id,
    interval_us; AUTOPILOT_VERSION: capabilities, flight_sw_version).
    """
    out = []
    for a in ack_results():
        if a["command"] not in (510, 512):
            continue
        rec = recording(a["stem"])
        want = "MESSAGE_INTERVAL" if a["command"] == 510 else (
            mavlink_dialect.mavlink_map[int(a["params"][0])].msgname)
        r = rec.first(want, a["t_wall"], t1=a["t_wall"] + 2.0)
        fields = None
        if r is not None and want == "MESSAGE_INTERVAL":
            fields = {"message_id": r.msg.message_id, "interval_us": r.msg.interval_us}
        elif r is not None and want == "AUTOPILOT_VERSION":
            fields = {"capabilities": r.msg.capabilities, "flight_sw_version": r.msg.flight_sw_version}
        out.append({"scenario": a["scenario"], "command": a["command"], "target": a["target"],
                    "param1": a["params"][0], "result": a["result"], "reply": r.name if r else None,
                    "reply_s": _dt(r, a["t_px4"]), "fields": fields})
    return tuple(out)


# --------------------------------------------------------------------------- modes, heartbeat


@functools.lru_cache(maxsize=None)
def _mode_changes(stem: str) -> tuple[dict, ...]:
    rec = recording(stem)
    out = []
    prev = None
    for f in _heartbeats_px4(rec):
        m = f.msg
        state = (m.custom_mode, m.base_mode, m.system_status)
        if state != prev:
            out.append({
                "source": "HEARTBEAT", "t_px4": f.t_px4, "t_wall": f.t_wall,
                "mode": px4_mode_name(m.custom_mode), "custom_mode": m.custom_mode,
                "base_mode": m.base_mode, "system_status": m.system_status, "armed": _armed(m),
                "before": None if prev is None else px4_mode_name(prev[0]),
                "scenario": rec.label_near(f.t_wall, ["hb_change"]),
            })
            prev = state
    prev = None
    for f in rec.select("CURRENT_MODE"):
        m = f.msg
        state = (m.custom_mode, m.intended_custom_mode)
        if state != prev:
            out.append({
                "source": "CURRENT_MODE", "t_px4": f.t_px4, "t_wall": f.t_wall,
                "mode": px4_mode_name(m.custom_mode), "custom_mode": m.custom_mode,
                "intended_mode": px4_mode_name(m.intended_custom_mode),
                "standard_mode": m.standard_mode,
                "before": None if prev is None else px4_mode_name(prev[0]),
                "scenario": rec.label_near(f.t_wall, ["current_mode_change"]),
            })
            prev = state
    out.sort(key=lambda d: d["t_wall"])
    return tuple(out)


def mode_timeline(scenario: str) -> list[dict]:
    """Mode changes of the PX4 run holding ``scenario``, labelled; those of that scenario.

    Reads: the scenario's tlog.  A HEARTBEAT entry is a change of (custom_mode,
    base_mode, system_status); a CURRENT_MODE entry a change of (custom_mode,
    intended_custom_mode).  Keys: source, t_px4, t_wall, mode, custom_mode,
    before, and base_mode/system_status/armed (HEARTBEAT) or intended_mode/
    standard_mode (CURRENT_MODE); scenario = label of the events.json
    hb_change/current_mode_change at the same wall time.
    """
    rec = recording_for(scenario)
    return [c for c in _mode_changes(rec.stem)
            if c["scenario"] is not None and scenario_matches(c["scenario"], scenario)]


@functools.lru_cache(maxsize=None)
def heartbeat_fields() -> dict:
    """PX4 HEARTBEAT fields per vehicle state, over all tlogs.

    Returns {'constant': {type, autopilot, mavlink_version: sorted values seen},
    'states': [{mode, custom_mode, base_mode, system_status, armed, count, stems}],
    'base_mode_by_state': {(mode, armed): sorted base_modes},
    'system_status_by_state': {(mode, armed): sorted system_status}}.
    """
    const = {"type": set(), "autopilot": set(), "mavlink_version": set()}
    states: dict[tuple, dict] = {}
    for stem, rec in recordings().items():
        for f in _heartbeats_px4(rec):
            m = f.msg
            for k in const:
                const[k].add(getattr(m, k))
            key = (m.custom_mode, m.base_mode, m.system_status)
            s = states.setdefault(key, {
                "mode": px4_mode_name(m.custom_mode), "custom_mode": m.custom_mode,
                "base_mode": m.base_mode, "system_status": m.system_status, "armed": _armed(m),
                "count": 0, "stems": set()})
            s["count"] += 1
            s["stems"].add(stem)
    base: dict[tuple, set] = {}
    status: dict[tuple, set] = {}
    for s in states.values():
        base.setdefault((s["mode"], s["armed"]), set()).add(s["base_mode"])
        status.setdefault((s["mode"], s["armed"]), set()).add(s["system_status"])
        s["stems"] = sorted(s["stems"])
    return {
        "constant": {k: sorted(v) for k, v in const.items()},
        "states": sorted(states.values(), key=lambda s: (s["custom_mode"], s["base_mode"], s["system_status"])),
        "base_mode_by_state": {k: sorted(v) for k, v in base.items()},
        "system_status_by_state": {k: sorted(v) for k, v in status.items()},
    }


@functools.lru_cache(maxsize=None)
def statustexts() -> tuple[dict, ...]:
    """Every PX4 STATUSTEXT, chunks reassembled (chunks share ``id``, ordered by chunk_seq).

    Reads: all tlogs; label from the events.json 'statustext' entry at the same
    wall time.  Keys: scenario, stem, t_px4, t_wall (first chunk), severity, id,
    chunks [(chunk_seq, text)], text (joined), ends_with_tab.
    """
    out = []
    for stem, rec in recordings().items():
        cur = None
        for f in rec.select("STATUSTEXT"):
            m = f.msg
            if cur is not None and cur["id"] == m.id and m.chunk_seq > cur["chunks"][-1][0]:
                cur["chunks"].append((m.chunk_seq, m.text))
                continue
            cur = {"scenario": rec.label_near(f.t_wall, ["statustext"]), "stem": stem,
                   "t_px4": f.t_px4, "t_wall": f.t_wall, "severity": m.severity, "id": m.id,
                   "chunks": [(m.chunk_seq, m.text)]}
            out.append(cur)
    for t in out:
        t["text"] = "".join(c for _, c in t["chunks"])
        t["ends_with_tab"] = t["text"].endswith("\t")
        t["chunks"] = tuple(t["chunks"])
    return tuple(out)


@functools.lru_cache(maxsize=None)
def parameters() -> dict[str, float | int]:
    """Parameters PX4 reported (PARAM_VALUE) in G1: {name: value}.

    Integer types (param_type 1-8) are encoded bytewise in the float (PX4 advertises
    MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): the float's bytes are the int's.
    """
    rec = recording_for("2")
    fmt = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}
    out: dict[str, float | int] = {}
    for f in rec.select("PARAM_VALUE"):
        m = f.msg
        if m.param_type in fmt:
            raw = struct.pack("<f", m.param_value)
            size = struct.calcsize(fmt[m.param_type])
            out[m.param_id] = struct.unpack(fmt[m.param_type], raw[:size])[0]
        else:
            out[m.param_id] = m.param_value
    return out


# --------------------------------------------------------------------------- offboard


@functools.lru_cache(maxsize=None)
def offboard_entry() -> tuple[dict, ...]:
    """DO_SET_MODE OFFBOARD (176: 1, 6) and the following ARM, per scenario.

    Reads: tlogs of every scenario that sends 176 with param2 = 6.  Keys:
    scenario, mode_before (CURRENT_MODE), set_mode_result, set_mode_latency_s,
    to_current_mode_offboard_s (first CURRENT_MODE OFFBOARD after the command,
    within 5 PX4 s), arm_result, arm_latency_s, armed_text_s (arm -> 'Armed by
    external command'), takeoff_text_s, in_air_s (EXTENDED_SYS_STATE IN_AIR),
    heartbeat_armed (base_mode, system_status) of the first armed HEARTBEAT.
    """
    out = []
    for a in ack_results():
        if a["command"] != 176 or a["params"][1] != 6 or a["target"] != (1, 1):
            continue
        rec = recording(a["stem"])
        cm = rec.first("CURRENT_MODE", a["t_wall"], lambda m: px4_mode_name(m.custom_mode) == "OFFBOARD")
        arm = next((b for b in ack_results() if b["stem"] == a["stem"] and b["command"] == 400
                    and b["params"][0] == 1 and 0 < b["t_wall"] - a["t_wall"] < 5.0), None)
        d = {"scenario": a["scenario"], "mode_before": _state_at(rec, a["t_wall"])["current_mode"],
             "set_mode_result": a["result"], "set_mode_latency_s": a["latency_s"],
             "to_current_mode_offboard_s": _dt(cm, a["t_px4"]) if cm and cm.t_px4 - a["t_px4"] < 5 else None,
             "arm_result": None}
        if arm is not None:
            t = arm["t_wall"]
            armed_t = _first_text(rec, t, "Armed by external command", t + 3)
            takeoff = _first_text(rec, t, "Takeoff detected", t + 3)
            air = rec.first("EXTENDED_SYS_STATE", t, lambda m: m.landed_state == 2, t1=t + 5)
            hb = next((f for f in _heartbeats_px4(rec, t, t + 3) if _armed(f.msg)), None)
            d.update({"arm_scenario": arm["scenario"], "arm_result": arm["result"], "arm_latency_s": arm["latency_s"],
                      "armed_text_s": _dt(armed_t, arm["t_px4"]), "takeoff_text_s": _dt(takeoff, arm["t_px4"]),
                      "in_air_s": _dt(air, arm["t_px4"]),
                      "heartbeat_armed": (hb.msg.base_mode, hb.msg.system_status) if hb else None})
        out.append(d)
    return tuple(out)


def _setpoint_gaps(rec: Recording, min_gap_s: float) -> list[tuple[Frame, Frame | None]]:
    """(last valid setpoint, next valid setpoint or None) pairs with PX4 gap > min_gap_s."""
    sps = [f for f in rec.select("SET_ATTITUDE_TARGET", sent=True) if valid_rate_setpoint(f.msg)]
    gaps = [(a, b) for a, b in zip(sps, sps[1:]) if b.t_px4 - a.t_px4 > min_gap_s]
    if sps:
        gaps.append((sps[-1], None))
    return gaps


@functools.lru_cache(maxsize=None)
def failsafe_timing() -> tuple[dict, ...]:
    """Every loss of valid setpoints (> 0.5 s PX4) that began while armed in OFFBOARD.

    A loss: no COMMAND_LONG from the companion from 0.2 s before the last valid
    setpoint until the stream resumes (or 15 s).

    Reads: tlogs of G4-G6 (6, 7b: stream stopped; 9c, 9d: stream of dropped
    type_mask 130).  Times relative to the last valid setpoint's send (PX4 clock):
    gap_s (None if the stream never resumed), failsafe_text_s ('Failsafe
    activated'), rtl_current_mode_s (first CURRENT_MODE not OFFBOARD) with
    rtl_mode/intended_mode, rtl_heartbeat_s with rtl_heartbeat (base_mode,
    system_status), landing_state_s (EXTENDED_SYS_STATE LANDING), texts
    [(dt, severity, text)] until resume; resume: mode_at_resume and
    back_to_offboard_s (resume -> CURRENT_MODE OFFBOARD, only if not in OFFBOARD
    at resume), heartbeat_after_return, in_air_after_resume_s (landed_state
    LANDING -> IN_AIR); invalid_setpoints (dropped ones sent during the gap, e.g.
    type_mask 130 with p = 0.3) and max_abs_rollspeed_1s (ATTITUDE, first 1 s:
    ~0 when the last valid zero-rate setpoint is held).
    Label: the events.json 'Failsafe activated' statustext, else the first entry after the gap start.
    """
    out = []
    for stem, rec in recordings().items():
        for last, nxt in _setpoint_gaps(rec, 0.5):
            st = _state_at(rec, last.t_wall + 1e-6)
            if not (st["armed"] and st["current_mode"] == "OFFBOARD"):
                continue
            t0, p0 = last.t_wall, last.t_px4
            t_end = nxt.t_wall if nxt else t0 + 15.0
            if rec.select("COMMAND_LONG", sent=True, t0=t0 - 0.2, t1=t_end):
                continue  # the companion commanded something (e.g. NAV_LAND): not a loss
            fs = _first_text(rec, t0, _FAILSAFE_TEXT, t_end)
            label = (rec.label_near(fs.t_wall, ["statustext"]) if fs else None) or rec.label_after(t0)
            cm = rec.first("CURRENT_MODE", t0, lambda m: px4_mode_name(m.custom_mode) != "OFFBOARD", t1=t_end)
            hb = next((f for f in _heartbeats_px4(rec, t0, t_end) if px4_mode_name(f.msg.custom_mode) != "OFFBOARD"), None)
            land = rec.first("EXTENDED_SYS_STATE", t0, lambda m: m.landed_state == 4, t1=t_end)
            d = {
                "scenario": label, "stem": stem, "t_last_setpoint_px4": p0,
                "gap_s": (nxt.t_px4 - p0) if nxt else None,
                "failsafe_text_s": _dt(fs, p0),
                "rtl_current_mode_s": _dt(cm, p0),
                "rtl_mode": px4_mode_name(cm.msg.custom_mode) if cm else None,
                "intended_mode": px4_mode_name(cm.msg.intended_custom_mode) if cm else None,
                "standard_mode": cm.msg.standard_mode if cm else None,
                "rtl_heartbeat_s": _dt(hb, p0),
                "rtl_heartbeat": (hb.msg.base_mode, hb.msg.system_status) if hb else None,
                "landing_state_s": _dt(land, p0),
                "texts": [(f.t_px4 - p0, f.msg.severity, f.msg.text) for f in _texts_between(rec, t0, t_end)],
                "mode_at_resume": None, "back_to_offboard_s": None, "in_air_after_resume_s": None,
                "invalid_setpoints": sum(1 for f in rec.select("SET_ATTITUDE_TARGET", sent=True, t0=t0, t1=t_end)
                                         if not valid_rate_setpoint(f.msg)),
                "max_abs_rollspeed_1s": max((abs(f.msg.rollspeed) for f in rec.select("ATTITUDE", t0=t0, t1=t0 + 1.0)),
                                            default=None),
            }
            if nxt is not None:
                rs = _state_at(rec, nxt.t_wall)
                d["mode_at_resume"] = rs["current_mode"]
                d["armed_at_resume"] = rs["armed"]
                if rs["current_mode"] != "OFFBOARD":
                    back = rec.first("CURRENT_MODE", nxt.t_wall, lambda m: px4_mode_name(m.custom_mode) == "OFFBOARD", t1=nxt.t_wall + 5)
                    d["back_to_offboard_s"] = _dt(back, nxt.t_px4)
                    if back is not None:
                        hb2 = rec.first("HEARTBEAT", back.t_wall, _is_px4_heartbeat)
                        d["heartbeat_after_return"] = (hb2.msg.base_mode, hb2.msg.system_status) if hb2 else None
                if rs["landed_state"] == 4:
                    air = rec.first("EXTENDED_SYS_STATE", nxt.t_wall, lambda m: m.landed_state == 2, t1=nxt.t_wall + 5)
                    d["in_air_after_resume_s"] = _dt(air, nxt.t_px4)
            out.append(d)
    return tuple(out)


# --------------------------------------------------------------------------- landing, disarm


def _lpos(rec: Recording, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LOCAL_POSITION_NED in a wall window: PX4 sample stamp (s), z, vz (NED, down +)."""
    fr = rec.select("LOCAL_POSITION_NED", t0=t0, t1=t1)
    return (np.array([f.msg.time_boot_ms * 1e-3 for f in fr]), np.array([f.msg.z for f in fr]),
            np.array([f.msg.vz for f in fr]))


def _contact(t: np.ndarray, vz: np.ndarray, fast: float, stop: float) -> int | None:
    """Index of the first sample with vz < stop after one with vz > fast (ground contact)."""
    seen = False
    for i, v in enumerate(vz):
        seen = seen or v > fast
        if seen and v < stop:
            return i
    return None


def _z_ground(rec: Recording, t_wall: float) -> float:
    """Ground z (NED): median LOCAL_POSITION_NED z in the 2 s before the last accepted arm before t_wall."""
    arms = [a for a in ack_results() if a["stem"] == rec.stem and a["command"] == 400
            and a["params"][0] == 1 and a["result"] == 0 and a["t_wall"] < t_wall]
    t_arm = arms[-1]["t_wall"]
    return float(np.median([f.msg.z for f in rec.select("LOCAL_POSITION_NED", t0=t_arm - 2.0, t1=t_arm)]))


@functools.lru_cache(maxsize=None)
def land_timing() -> tuple[dict, ...]:
    """MAV_CMD_NAV_LAND (21) from OFFBOARD hover: ACK, texts, landed_state, touchdown, disarm.

    Reads: tlogs of 7c (G4) and 9 (G6).  Times after the command (PX4 clock):
    ack_s, text_s ('Landing at current position'), auto_land_s (CURRENT_MODE
    AUTO.LAND), landed_states [(dt, state)] until disarm, touchdown_s (first
    LOCAL_POSITION_NED sample, by its stamp, with vz < 0.1 m/s after vz > 0.2),
    landing_detected_s (text), on_ground_s (landed_state 1), disarm_text_s
    ('Disarmed by landing'), disarm_heartbeat_s, disarm_after_landing_detected_s
    (text to text: COM_DISARM_LAND to 4 ms), disarm_after_on_ground_s (the 5 Hz
    EXTENDED_SYS_STATE lags up to 0.2 s), mode_after_disarm,
    heartbeat_after_disarm, and the descent: height_m (ground z before the last
    arming - z at command), vz_fast_median (more than 1 m above ground),
    vz_final_median (last 0.5 m), vz_peak.
    """
    out = []
    for a in _acks(command=21):
        rec = recording(a["stem"])
        t, p = a["t_wall"], a["t_px4"]
        end = t + 15.0
        disarm = _first_text(rec, t, "Disarmed by landing", end)
        hb_dis = next((f for f in _heartbeats_px4(rec, t, end) if not _armed(f.msg)), None)
        t_stop = (hb_dis.t_wall if hb_dis else end)
        states, prev = [], _state_at(rec, t)["landed_state"]
        for f in rec.select("EXTENDED_SYS_STATE", t0=t, t1=t_stop):
            if f.msg.landed_state != prev:
                states.append((f.t_px4 - p, f.msg.landed_state))
                prev = f.msg.landed_state
        on_ground = next((dt for dt, s in states if s == 1), None)
        ts, z, vz = _lpos(rec, t - 0.5, t_stop)
        i_td = _contact(ts, vz, 0.2, 0.1)
        td = float(ts[i_td] - p) if i_td is not None else None
        z_cmd = float(np.interp(p, ts, z))
        z_g = _z_ground(rec, t)
        desc = dict(height_m=z_g - z_cmd, vz_fast_median=None, vz_final_median=None, vz_peak=None)
        if i_td is not None:
            sel = (ts >= p) & (ts < ts[i_td])
            desc.update({
                "vz_fast_median": float(np.median(vz[sel & (z < z_g - 1.0)])),
                "vz_final_median": float(np.median(vz[sel & (z > z_g - 0.5)])),
                "vz_peak": float(vz[sel].max()),
            })
        cm_land = rec.first("CURRENT_MODE", t, lambda m: px4_mode_name(m.custom_mode) == "AUTO.LAND", t1=end)
        cm_after = rec.first("CURRENT_MODE", disarm.t_wall, t1=end + 5) if disarm else None
        detected = _first_text(rec, t, "Landing detected", end)
        out.append({
            "scenario": a["scenario"], "stem": a["stem"], "result": a["result"], "ack_s": a["latency_s"],
            "text_s": _dt(_first_text(rec, t, "Landing at current position", end), p),
            "auto_land_s": _dt(cm_land, p),
            "landed_states": states, "touchdown_s": td,
            "landing_detected_s": _dt(detected, p), "on_ground_s": on_ground,
            "disarm_text_s": _dt(disarm, p), "disarm_heartbeat_s": _dt(hb_dis, p),
            "disarm_after_on_ground_s": (disarm.t_px4 - p - on_ground) if disarm and on_ground is not None else None,
            "disarm_after_landing_detected_s": (disarm.t_px4 - detected.t_px4) if disarm and detected else None,
            "mode_after_disarm": px4_mode_name(cm_after.msg.custom_mode) if cm_after else None,
            "heartbeat_after_disarm": (hb_dis.msg.base_mode, hb_dis.msg.system_status) if hb_dis else None,
            **desc,
        })
    return tuple(out)


@functools.lru_cache(maxsize=None)
def disarm_in_air() -> dict:
    """Scenario 8 (G5): COMPONENT_ARM_DISARM p1 = 0 in the air, p2 = 0 then p2 = 21196.

    Returns {'normal': {...}, 'forced': {...}}, each: result, latency_s, texts
    [(dt, severity, text)] within 1 s, armed_after (first HEARTBEAT after the
    ACK), mode_after; forced also: on_ground_s (landed_state ON_GROUND),
    z_on_ground_m (z when PX4 reported it), height_m (ground z before arming -
    z at command), impact_s (midpoint of the last LOCAL_POSITION_NED stamp with
    vz > 1 m/s and the next, stopped, one: +-10 ms at 50 Hz), peak_descent_mps,
    free_fall_s = sqrt(2 h / g), setpoints_after (sent in the 3 s after: the
    companion kept streaming), heartbeat_after (base_mode, system_status).
    """
    out = {}
    for a in _acks("8", command=400):
        if a["params"][0] != 0:
            continue
        rec = recording(a["stem"])
        t, p = a["t_wall"], a["t_px4"]
        hb = rec.first("HEARTBEAT", t + (a["latency_wall_s"] or 0), _is_px4_heartbeat)
        d = {"scenario": a["scenario"], "param2": a["params"][1], "result": a["result"], "latency_s": a["latency_s"],
             "texts": [(f.t_px4 - p, f.msg.severity, f.msg.text) for f in _texts_between(rec, t, t + 1.0)],
             "armed_after": _armed(hb.msg) if hb else None,
             "mode_after": px4_mode_name(hb.msg.custom_mode) if hb else None,
             "heartbeat_after": (hb.msg.base_mode, hb.msg.system_status) if hb else None}
        if a["params"][1] == 21196:
            g = rec.first("EXTENDED_SYS_STATE", t, lambda m: m.landed_state == 1)
            ts, z, vz = _lpos(rec, t - 0.2, t + 3.0)
            i = _contact(ts, vz, 1.0, 0.5)
            h = _z_ground(rec, t) - float(np.interp(p, ts, z))
            d.update({
                "on_ground_s": _dt(g, p),
                "z_on_ground_m": float(np.interp(g.t_px4, ts, z)) if g else None,
                "impact_s": float(0.5 * (ts[i - 1] + ts[i]) - p) if i is not None else None,
                "peak_descent_mps": float(vz[(ts >= p) & (ts <= ts[i])].max()) if i is not None else None,
                "height_m": h,
                "free_fall_s": math.sqrt(2 * h / GRAVITY_MPS2),
                "setpoints_after": len(rec.select("SET_ATTITUDE_TARGET", sent=True, t0=t, t1=t + 3.0)),
            })
        out["forced" if a["params"][1] == 21196 else "normal"] = d
    return out


@functools.lru_cache(maxsize=None)
def auto_disarm_preflight() -> dict:
    """Scenario 3b (G2): armed in AUTO.LOITER without takeoff -> auto-disarm (COM_DISARM_PRFLT).

    Keys: result (arm ACK), armed_heartbeat (base_mode, system_status), text_s
    ('Disarmed by auto preflight disarming' after the arm command), heartbeat_s
    (first disarmed HEARTBEAT), mode while armed, landed_state while armed.
    """
    a = next(a for a in _acks("3", command=400) if a["result"] == 0)
    rec = recording(a["stem"])
    t, p = a["t_wall"], a["t_px4"]
    text = _first_text(rec, t, "Disarmed by auto preflight disarming", t + 30)
    hbs = _heartbeats_px4(rec, t, t + 30)
    armed = next((f for f in hbs if _armed(f.msg)), None)
    dis = next((f for f in hbs if armed and f.t_wall > armed.t_wall and not _armed(f.msg)), None)
    st = _state_at(rec, armed.t_wall + 1e-6) if armed else {}
    return {"scenario": a["scenario"], "result": a["result"], "latency_s": a["latency_s"],
            "armed_text_s": _dt(_first_text(rec, t, "Armed by external command", t + 2), p),
            "armed_heartbeat": (armed.msg.base_mode, armed.msg.system_status) if armed else None,
            "mode_armed": st.get("mode"), "landed_state_armed": st.get("landed_state"),
            "text_s": _dt(text, p), "heartbeat_s": _dt(dis, p)}


# --------------------------------------------------------------------------- dynamics


def step_metrics(t_on: float, t_off: float, amplitude: float, t, y, baseline_s: float = 0.1) -> dict:
    """Rising/falling edge timing and overshoot of a response y(t) to a command pulse.

    y0 = mean of y over [t_on - baseline_s, t_on).  Rising: t_f = first crossing of
    y - y0 >= f * A after t_on (linear interpolation between samples), f in 10,
    50, 63, 90 %; peak over [t_on, t_off + 0.2 s).  Falling: first crossing of
    y - y0 <= (1 - f) * A after t_off.  Times in s after the edge.  overshoot =
    peak / A - 1.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    base = (t >= t_on - baseline_s) & (t < t_on)
    y0 = float(np.mean(y[base])) if base.any() else 0.0
    d = (y - y0) / amplitude

    def cross(t_edge, level, rising):
        idx = np.flatnonzero(t >= t_edge)
        for k in idx[1:]:
            a, b = d[k - 1], d[k]
            if (rising and a < level <= b) or (not rising and a > level >= b):
                return float(t[k - 1] + (level - a) / (b - a) * (t[k] - t[k - 1]) - t_edge)
        return None

    win = (t >= t_on) & (t < t_off + 0.2)
    k_peak = np.flatnonzero(win)[np.argmax(d[win])]
    out = {f"rise_t{p}_s": cross(t_on, p / 100, True) for p in (10, 50, 63, 90)}
    out.update({f"fall_t{p}_s": cross(t_off, 1 - p / 100, False) for p in (10, 50, 90)})
    out.update({"peak": float(d[k_peak] * amplitude), "peak_at_s": float(t[k_peak] - t_on),
                "overshoot": float(d[k_peak] - 1.0), "baseline": y0})
    return out


def _zoh(t_cmd, u, grid):
    """Zero-order hold of samples (t_cmd, u) on grid."""
    i = np.searchsorted(np.asarray(t_cmd), grid, side="right") - 1
    return np.where(i >= 0, np.asarray(u)[np.maximum(i, 0)], 0.0)


def xcorr_lag(t_cmd, u, t, y, t0: float, t1: float, max_lag_s: float = 0.3, dt: float = 0.001) -> float:
    """Lag (s) maximising the correlation of y(t) with the held command u(t - lag) on [t0, t1).

    u: zero-order hold of the command samples; y: linear interpolation of the response;
    both on a dt grid, means removed.  Resolution dt.
    """
    grid = np.arange(t0, t1, dt)
    yy = np.interp(grid, t, y)
    yy = yy - yy.mean()
    best, best_lag = -np.inf, 0.0
    for k in range(int(round(max_lag_s / dt)) + 1):
        uu = _zoh(t_cmd, u, grid - k * dt)
        uu = uu - uu.mean()
        c = float(np.dot(uu, yy))
        if c > best:
            best, best_lag = c, k * dt
    return best_lag


def fopdt_fit(t_on: float, t_end: float, amplitude: float, t, y, baseline_s: float = 0.1) -> dict:
    """Least-squares first-order-plus-dead-time fit to a step response on [t_on, t_end).

    Model y = y0 + K A (1 - exp(-(t - t_on - theta) / tau)) for t > t_on + theta, else y0.
    Returns {'dead_time_s', 'tau_s', 'gain', 'rms'}.
    """
    from scipy.optimize import least_squares

    t, y = np.asarray(t, float), np.asarray(y, float)
    base = (t >= t_on - baseline_s) & (t < t_on)
    y0 = float(np.mean(y[base])) if base.any() else 0.0
    sel = (t >= t_on) & (t < t_end)
    tt, yy = t[sel] - t_on, y[sel] - y0

    def model(x):
        theta, tau, k = x
        s = np.clip(tt - theta, 0.0, None)
        return k * amplitude * (1.0 - np.exp(-s / tau))

    r = least_squares(lambda x: model(x) - yy, x0=[0.03, 0.05, 1.0],
                      bounds=([0.0, 1e-3, 0.1], [0.5, 1.0, 3.0]))
    return {"dead_time_s": float(r.x[0]), "tau_s": float(r.x[1]), "gain": float(r.x[2]),
            "rms": float(np.sqrt(np.mean(r.fun ** 2)))}


@functools.lru_cache(maxsize=None)
def rate_step_response() -> dict:
    """Scenario 11 (G6): roll-rate pulses p = 0.5 rad/s for 0.5 s, then p = 0 for 1 s.

    Reads: G6 tlog.  Command: every sent SET_ATTITUDE_TARGET (send time mapped to
    PX4 time, body_roll_rate).  Response: ATTITUDE.rollspeed and ODOMETRY.rollspeed
    at their PX4 stamps.  Returns {'command': (t, p), 'attitude': (t, p),
    'odometry': (t, p), 'pulses': [{t_on, t_off, t_zero_end, amplitude,
    xcorr_lag_s, xcorr_lag_odometry_s, fopdt: {...}, **step_metrics}]}.
    A pulse is a run of samples with body_roll_rate == its first value > 0.2,
    followed by exact zeros (the script's open-loop hold).
    """
    rec = recording_for("11")
    sp = rec.select("SET_ATTITUDE_TARGET", sent=True)
    tc = np.array([f.t_px4 for f in sp])
    pc = np.array([f.msg.body_roll_rate for f in sp])
    att = rec.select("ATTITUDE")
    ta = np.array([f.msg.time_boot_ms * 1e-3 for f in att])
    pa = np.array([f.msg.rollspeed for f in att])
    od = rec.select("ODOMETRY")
    to = np.array([f.msg.time_usec * 1e-6 for f in od])
    po = np.array([f.msg.rollspeed for f in od])
    pulses = []
    i = 0
    n = len(pc)
    while i < n:
        if pc[i] > 0.2 and (i == 0 or pc[i - 1] != pc[i]):
            amp = pc[i]
            j = i
            while j < n and pc[j] == amp:
                j += 1
            k = j
            while k < n and pc[k] == 0.0:
                k += 1
            if j < n and k - j > 10 and tc[j] - tc[i] > 0.2:
                t_on, t_off, t_z = tc[i], tc[j], tc[k - 1]
                m = step_metrics(t_on, t_off, amp, ta, pa)
                w0, w1 = t_on - 0.2, t_z
                pulses.append({
                    "t_on": float(t_on), "t_off": float(t_off), "t_zero_end": float(t_z), "amplitude": float(amp),
                    "xcorr_lag_s": xcorr_lag(tc, pc, ta, pa, w0, w1),
                    "xcorr_lag_odometry_s": xcorr_lag(tc, pc, to, po, w0, w1),
                    "fopdt": fopdt_fit(t_on, t_off, amp, ta, pa),
                    **m,
                })
            i = k
        else:
            i += 1
    return {"command": (tc, pc), "attitude": (ta, pa), "odometry": (to, po), "pulses": pulses}


def _longest_constant_run(values: np.ndarray, times: np.ndarray) -> tuple[int, int]:
    """[i, j) of the longest (in time) run of exactly equal consecutive values."""
    best, i = (0, 1), 0
    while i < len(values):
        j = i + 1
        while j < len(values) and values[j] == values[i]:
            j += 1
        if times[j - 1] - times[i] > times[best[1] - 1] - times[best[0]]:
            best = (i, j)
        i = j
    return best


@functools.lru_cache(maxsize=None)
def hover_thrust() -> dict:
    """Hover throttle in rate mode, scenario 11 (G6), and the scenario 5 hold (G4).

    Scenario 11: the open-loop phase is the longest run of identical sent thrust;
    the hover window is the 5 PX4 s before it.  hover_thrust = mean(thrust *
    cos(roll) cos(pitch)) * g / (g - a_z), a_z = slope of LOCAL_POSITION_NED vz
    (NED, m/s^2) over the window (vertical force balance, thrust linear in
    throttle as in SIH).  open_loop: its thrust, duration_s, dz_m (z end - z
    start, + = down), vz_end.  hold_s5: the 10 s before the G4 stream first
    stopped (scenario 6 begins): thrust_mean, z_mean, z_std, horizontal_drift_m,
    body_rates_max.  sih_hover = SIH_MASS g / (4 SIH_T_MAX) from parameters().
    """
    g = GRAVITY_MPS2
    rec = recording_for("11")
    sp = [f for f in rec.select("SET_ATTITUDE_TARGET", sent=True) if valid_rate_setpoint(f.msg)]
    th = np.array([f.msg.thrust for f in sp])
    tp = np.array([f.t_px4 for f in sp])
    tw = np.array([f.t_wall for f in sp])
    i0, i1 = _longest_constant_run(th, tp)
    sel = (tp >= tp[i0] - 5.0) & (tp < tp[i0])
    w0, w1 = tw[sel][0], tw[i0]
    att = rec.select("ATTITUDE", t0=w0 - 0.1, t1=w1 + 0.1)
    ta = np.array([f.msg.time_boot_ms * 1e-3 for f in att])
    cos_tilt = np.interp(tp[sel], ta, [math.cos(f.msg.roll) * math.cos(f.msg.pitch) for f in att])
    ts, _, vz = _lpos(rec, w0, w1)
    a_z = float(np.polyfit(ts, vz, 1)[0])
    _, z2, vz2 = _lpos(rec, tw[i0], tw[i1 - 1])
    result = {
        "scenario": "11",
        "window_s": float(tp[i0] - tp[sel][0]),
        "thrust_mean": float(np.mean(th[sel])), "thrust_std": float(np.std(th[sel])),
        "cos_tilt_mean": float(np.mean(cos_tilt)), "a_z": a_z, "vz_mean": float(np.mean(vz)),
        "hover_thrust": float(np.mean(th[sel] * cos_tilt)) * g / (g - a_z),
        "open_loop": {"thrust": float(th[i0]), "duration_s": float(tp[i1 - 1] - tp[i0]),
                      "dz_m": float(z2[-1] - z2[0]), "vz_end": float(vz2[-1])},
    }
    prm = parameters()
    if "SIH_MASS" in prm and "SIH_T_MAX" in prm:
        result["sih_hover"] = prm["SIH_MASS"] * g / (4 * prm["SIH_T_MAX"])
    rec5 = recording_for("5")
    gaps = _setpoint_gaps(rec5, 0.5)
    if gaps:
        t_stop = gaps[0][0].t_wall
        sps = rec5.select("SET_ATTITUDE_TARGET", sent=True, t0=t_stop - 10.0, t1=t_stop + 1e-6)
        lp = rec5.select("LOCAL_POSITION_NED", t0=t_stop - 10.0, t1=t_stop)
        result["hold_s5"] = {
            "thrust_mean": float(np.mean([f.msg.thrust for f in sps])),
            "z_mean": float(np.mean([f.msg.z for f in lp])),
            "z_std": float(np.std([f.msg.z for f in lp])),
            "horizontal_drift_m": float(math.hypot(lp[-1].msg.x - lp[0].msg.x, lp[-1].msg.y - lp[0].msg.y)),
            "body_rates_max": float(max(max(abs(f.msg.body_roll_rate), abs(f.msg.body_pitch_rate),
                                            abs(f.msg.body_yaw_rate)) for f in sps)),
        }
    return result


@functools.lru_cache(maxsize=None)
def timesync_replies() -> dict:
    """TIMESYNC on the companion link (all tlogs).

    'replies': for each companion request (sent, tc1 = 0): ts1, PX4's reply
    (tc1 != 0, ts1 echoed): tc1_s (PX4 boot s), rtt_wall_s, tc1_minus_clock_s
    (tc1 - PX4Clock at the reply; the replies are not clock anchors, so this is
    an independent check), tc1_on_4ms_grid.  'px4_requests': count, hz (PX4
    time, median over runs), all_tc1_zero, ts1_on_4ms_grid.  'companion_answers':
    number of replies the companion sent to PX4's requests (scenario 10), and
    'texts_during_answers' (STATUSTEXT while it did).
    """
    replies, reqs, answers, texts = [], [], 0, 0
    hz = []
    for stem, rec in recordings().items():
        rx = rec.select("TIMESYNC")
        by_ts1 = {}
        for f in rx:
            if f.msg.tc1 != 0:
                by_ts1.setdefault(f.msg.ts1, f)
        px4_req = [f for f in rx if f.msg.tc1 == 0]
        reqs.extend((f, rec) for f in px4_req)
        if len(px4_req) > 10:
            hz.append((len(px4_req) - 1) / (px4_req[-1].t_px4 - px4_req[0].t_px4))
        sent = rec.select("TIMESYNC", sent=True)
        ans = [f for f in sent if f.msg.tc1 != 0]
        answers += len(ans)
        if ans:
            texts += len(_texts_between(rec, ans[0].t_wall, ans[-1].t_wall + 1.0))
        for f in sent:
            if f.msg.tc1 != 0:
                continue
            r = by_ts1.get(f.msg.ts1)
            replies.append({
                "stem": stem, "ts1": f.msg.ts1, "replied": r is not None,
                "tc1_s": r.msg.tc1 * 1e-9 if r else None,
                "rtt_wall_s": r.t_wall - f.t_wall if r else None,
                "tc1_minus_clock_s": r.msg.tc1 * 1e-9 - r.t_px4 if r else None,
                "tc1_on_4ms_grid": (r.msg.tc1 % 4_000_000 == 0) if r else None,
            })
    return {
        "replies": replies,
        "px4_requests": {
            "count": len(reqs), "hz": float(np.median(hz)) if hz else None,
            "all_tc1_zero": all(f.msg.tc1 == 0 for f, _ in reqs),
            "ts1_on_4ms_grid": all(f.msg.ts1 % 4_000_000 == 0 for f, _ in reqs),
        },
        "companion_answers": answers,
        "texts_during_answers": texts,
    }
