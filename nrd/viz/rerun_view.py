"""A rerun view of one flight, live from the daemon or replayed from a flight log.

Uses rerun-sdk's own API only (``rr.RecordingStream`` with its ``save`` /
``spawn`` / ``connect_grpc`` sinks, ``rr.log``, ``set_time`` and a blueprint sent
from code), no hand-made protocol.  Time: the ``flight_time`` timeline is the
daemon's ``t`` (seconds, a duration).

Entities (world = NED, metres; body = FRD):

* ``world/geofence`` (Boxes3D), ``world/reference_path`` (LineStrips3D) -- static, once;
* ``world/vehicle`` -- Transform3D (translation, body FRD -> NED quaternion) with body axes;
* ``world/trail`` -- the last positions flown (LineStrips3D);
* ``world/reference`` r(t) and ``world/prediction`` rho, the predicted output at t+T (Points3D);
* ``plots/position/{x,y,z}`` [measured, reference], ``plots/error`` |p - r|,
  ``plots/rates/{p,q,r}`` [commanded, measured, +limit, -limit] (barrier limits
  ``controller.rate_limit_radps``), ``plots/thrust/newton`` [command, min, max],
  ``plots/thrust/normalized`` (throttle), ``plots/timing/compute_us``,
  ``plots/timing/latency_ms`` [pose-to-command latency, deadline jitter];
  ``plots/timing/capture_to_command_ms`` [the pose's capture to the command on the wire: the latency budget];
* ``events`` -- TextLog of mode changes, guard events, commands and stops.

Never delays the control loop: :meth:`RerunView.on_tick` keeps every
``decimate``-th row and splits its logging into four groups done on the
following ticks (one group a tick), so the per-tick cost is about a quarter of
one sample's logging; rerun's batcher sends on its own threads.  The queue is
bounded (oldest samples dropped if a sink cannot keep up).
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from nrd.core.frames import quat_from_euler
from nrd.core.numeric import all_finite

__all__ = ["RerunView", "parse_rerun_args", "ENTITY_PATHS", "MODES", "TIMELINE"]

MODES = ("spawn", "connect", "save")
TIMELINE = "flight_time"
APPLICATION_ID = "nrd"
TRAIL_POINTS = 400
_QUEUE_MAX = 256  # pending logging jobs (64 samples); beyond this the oldest are dropped

ENTITY_PATHS = (
    "/world/geofence", "/world/reference_path", "/world/vehicle", "/world/trail", "/world/reference",
    "/world/prediction", "/plots/position/x", "/plots/position/y", "/plots/position/z", "/plots/error",
    "/plots/rates/p", "/plots/rates/q", "/plots/rates/r", "/plots/thrust/newton", "/plots/thrust/normalized",
    "/plots/timing/compute_us", "/plots/timing/latency_ms", "/events",
)


class RerunUnavailable(ValueError):
    """rerun-sdk is not importable here (it ships no wheel for 32-bit ARM: pyproject's environment marker)."""


def rerun_missing_message(machine: str) -> str:
    """One line: why ``--rerun`` / ``nrd replay`` cannot run on ``machine`` and what to do (issue #26)."""
    return (f"rerun-sdk is not installed on this {machine} machine (rerun publishes no wheel for 32-bit ARM, so nrd "
            f"installs without it there): --rerun and `nrd replay` need it. Fly without --rerun (the run directory "
            f"keeps every tick: `nrd report RUN_DIR` draws the plots), or install rerun-sdk where it has wheels "
            f"(64-bit OS: aarch64, x86_64) with `pip install rerun-sdk` and replay the run there")


def import_rerun():
    """The ``rerun`` module, or :class:`RerunUnavailable` with :func:`rerun_missing_message`."""
    import platform

    try:
        import rerun
    except ImportError as exc:
        raise RerunUnavailable(rerun_missing_message(platform.machine() or "unknown")) from exc
    return rerun


def require_rerun() -> None:
    """Fail before anything starts where rerun-sdk cannot be imported (no import of rerun itself: it is slow)."""
    import importlib.util
    import platform
    import sys

    if sys.modules.get("rerun", ...) is None or importlib.util.find_spec("rerun") is None:
        raise RerunUnavailable(rerun_missing_message(platform.machine() or "unknown"))


def parse_rerun_args(values: Optional[Sequence[str]]) -> Optional[tuple[str, Optional[str]]]:
    """``--rerun MODE [ARG]`` -> (mode, target): ``spawn``; ``connect [URL]``; ``save FILE.rrd``.

    Raises ValueError naming the problem and the accepted forms.
    """
    if values is None:
        return None
    require_rerun()
    usage = "use --rerun spawn | --rerun connect [rerun+http://HOST:9876/proxy] | --rerun save FILE.rrd"
    vals = list(values)
    if not vals or len(vals) > 2:
        raise ValueError(f"--rerun takes a mode and at most one argument, got {vals}; {usage}")
    mode = vals[0]
    arg = vals[1] if len(vals) > 1 else None
    if mode not in MODES:
        raise ValueError(f"--rerun mode {mode!r} is not one of {', '.join(MODES)}; {usage}")
    if mode == "spawn":
        if arg is not None:
            raise ValueError(f"--rerun spawn takes no argument (got {arg!r}); {usage}")
        return mode, None
    if mode == "connect":
        if arg is not None and not arg.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ValueError(f"--rerun connect URL {arg!r} must start with rerun+http://, rerun+https:// or "
                             f"rerun:// (e.g. rerun+http://192.168.1.10:9876/proxy); {usage}")
        return mode, arg
    if arg is None:
        raise ValueError(f"--rerun save needs a file name ending in .rrd; {usage}")
    path = Path(arg)
    if path.suffix != ".rrd":
        raise ValueError(f"--rerun save {arg!r}: the file name must end in .rrd")
    if path.is_dir():
        raise ValueError(f"--rerun save {arg!r} is a directory; pass a file name ending in .rrd")
    if not path.parent.exists() or not path.parent.is_dir():
        raise ValueError(f"--rerun save {arg!r}: directory {path.parent} does not exist")
    return mode, str(path)


def _f(row: Mapping[str, Any], key: str) -> float:
    v = row.get(key)
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


class RerunView:
    """Streams one flight into rerun; ``on_tick(t, row)``, ``on_event(t, kind, fields)``, ``close()``.

    ``row`` holds the flight-log columns (:data:`nrd.records.ticks_schema.LOG_COLUMNS`) and, when
    known, the measured body rates ``p_meas, q_meas, r_meas`` (rad/s).
    ``traj``: the trajectory whose path is drawn once (sampled over ``path_duration_s``,
    else its period/duration, else 30 s), or None with ``reference_path`` (N x 3, NED).
    ``geofence``: (min_ned, max_ned) or None.  ``limits``: mapping with
    ``rate_limit_radps`` (3), ``thrust_min_n``, ``thrust_max_n`` (any may be absent).
    """

    def __init__(self, mode: str, target: Optional[str] = None, *, traj=None, geofence=None,
                 limits: Optional[Mapping[str, Any]] = None, decimate: int = 4,
                 reference_path: Optional[np.ndarray] = None, path_duration_s: Optional[float] = None,
                 recording=None, vehicle: Optional[str] = None, origin_ned_m=None, own_sink: bool = True):
        """``vehicle``: one vehicle of a fleet in a shared ``recording`` (nrd.fleet): its entities under
        ``world/<vehicle>/`` (placed at ``origin_ned_m`` in the room: its local frame), ``plots/<vehicle>/`` and
        ``events/<vehicle>``; ``own_sink`` False: another view of the recording opened the sink and closes it."""
        rr = import_rerun()

        if mode not in MODES:
            raise ValueError(f"rerun mode {mode!r} is not one of {', '.join(MODES)}")
        if decimate < 1:
            raise ValueError(f"decimate must be >= 1, got {decimate}")
        self.rr = rr
        self.mode, self.target = mode, target
        self.decimate = int(decimate)
        lim = dict(limits or {})
        self.rate_limits = tuple(float(x) for x in lim.get("rate_limit_radps", (math.nan,) * 3))
        self.thrust_range = (float(lim.get("thrust_min_n", math.nan)), float(lim.get("thrust_max_n", math.nan)))
        self.rec = recording or rr.RecordingStream(APPLICATION_ID)
        self.vehicle, self.own_sink = vehicle, bool(own_sink)
        bp = self.blueprint()
        if self.own_sink:
            self._open_sink(mode, target, bp)
        self._ticks = 0
        self._samples = 0
        self._jobs: deque = deque()
        self.dropped = 0
        self._trail: deque = deque(maxlen=TRAIL_POINTS)
        self._g3 = 0
        self._closed = False
        if vehicle is not None:
            o = [float(v) for v in (origin_ned_m if origin_ned_m is not None else (0.0, 0.0, 0.0))]
            self.rec.log(f"world/{vehicle}", rr.Transform3D(translation=o), static=True)
        self._log_static(traj, geofence, reference_path, path_duration_s)

    def _open_sink(self, mode: str, target: Optional[str], bp) -> None:
        if mode == "save":
            if not target:
                raise ValueError("rerun save needs a file name ending in .rrd")
            self.rec.save(target, default_blueprint=bp)
        elif mode == "spawn":
            self.rec.spawn(default_blueprint=bp)
        else:
            self.rec.connect_grpc(target, default_blueprint=bp)

    def _path(self, path: str) -> str:
        """``path`` under this vehicle's own branch (a fleet's view), else as it is."""
        if self.vehicle is None:
            return path
        head, _, rest = path.partition("/")
        return f"{head}/{self.vehicle}" + (f"/{rest}" if rest else "")

    def _log(self, path: str, *args, **kwargs) -> None:
        self.rec.log(self._path(path), *args, **kwargs)

    # --- layout ------------------------------------------------------------------------------

    def blueprint(self):
        """3D view | time series (position per axis, error, rates, thrust, timing) | text log; a fleet's: the room
        with every vehicle, every vehicle's plots, every vehicle's events."""
        import rerun.blueprint as rrb

        ts = rrb.TimeSeriesView
        if self.vehicle is not None:
            return rrb.Blueprint(rrb.Horizontal(
                rrb.Vertical(rrb.Spatial3DView(origin="/world", name="the room (NED), every vehicle"),
                             rrb.TextLogView(origin="/events", name="events"), row_shares=[3, 1]),
                ts(origin="/plots", name="every vehicle"), column_shares=[2, 3]), collapse_panels=True)
        plots = rrb.Vertical(
            rrb.Horizontal(*(ts(origin=f"/plots/position/{a}", name=f"position {a} (m)") for a in "xyz")),
            rrb.Horizontal(ts(origin="/plots/error", name="tracking error (m)"),
                           ts(origin="/plots/thrust", name="thrust (N, normalized)")),
            rrb.Horizontal(*(ts(origin=f"/plots/rates/{a}", name=f"rate {a} (rad/s)") for a in "pqr")),
            rrb.Horizontal(ts(origin="/plots/timing/compute_us", name="compute (us)"),
                           ts(origin="/plots/timing/latency_ms", name="latency, jitter (ms)")),
        )
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(rrb.Spatial3DView(origin="/world", name="flight (NED)"),
                             rrb.TextLogView(origin="/events", name="events"), row_shares=[3, 1]),
                plots, column_shares=[2, 3]),
            collapse_panels=True,
        )

    def _log_static(self, traj, geofence, reference_path, path_duration_s) -> None:
        rr, rec = self.rr, self.rec
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)  # NED: z down
        if geofence is not None:
            lo, hi = np.asarray(geofence[0], float), np.asarray(geofence[1], float)
            self._log("world/geofence", rr.Boxes3D(mins=[lo], sizes=[hi - lo], colors=[(255, 80, 80)],
                                                 labels=["geofence"]), static=True)
        path = reference_path
        if path is None and traj is not None:
            span = path_duration_s or getattr(traj, "duration_s", None) or getattr(traj, "period_s", None) or 30.0
            ts = np.linspace(0.0, float(span), min(2000, max(50, int(span * 50))))
            path = np.array([traj.sample(float(t)).pos_ned_m for t in ts])
        if path is not None and len(path):
            path = np.asarray(path, float)
            path = path[np.all(np.isfinite(path), axis=1)]
            self._log("world/reference_path", rr.LineStrips3D([path], colors=[(120, 120, 255)], radii=[0.01]),
                    static=True)
        style = [
            ("plots/position/x", ["x", "x ref"]), ("plots/position/y", ["y", "y ref"]),
            ("plots/position/z", ["z", "z ref"]), ("plots/error", ["|p - r|"]),
            ("plots/thrust/newton", ["thrust cmd (N)", "min (N)", "max (N)"]),
            ("plots/thrust/normalized", ["throttle (0..1)"]),
            ("plots/timing/compute_us", ["compute (us)"]),
            ("plots/timing/latency_ms", ["pose-to-command latency (ms)", "deadline jitter (ms)"]),
        ] + [(f"plots/rates/{a}", [f"{a} cmd", f"{a} measured", "+barrier limit", "-barrier limit"]) for a in "pqr"]
        for path_, names in style:
            self._log(path_, rr.SeriesLines(names=names), static=True)
        self._log("world/reference", rr.Points3D.from_fields(colors=[(80, 80, 255)], radii=[0.04]), static=True)
        self._log("world/prediction", rr.Points3D.from_fields(colors=[(255, 160, 0)], radii=[0.04]), static=True)
        self._log("world/vehicle", rr.TransformAxes3D(0.3), static=True)

    # --- the daemon hook -----------------------------------------------------------------------

    def on_tick(self, t: float, row: Mapping[str, Any]) -> None:
        """Keep every ``decimate``-th row; log one group of pending work (bounded cost per tick)."""
        if self._closed:
            return
        if self._ticks % self.decimate == 0:
            sample = (float(t), dict(row))
            self._jobs.extend((g, sample) for g in range(4))
            while len(self._jobs) > _QUEUE_MAX:
                self._jobs.popleft()
                self.dropped += 1
            self._samples += 1
        self._ticks += 1
        n = 1 if self.decimate >= 4 else math.ceil(4 / self.decimate)
        for _ in range(min(n, len(self._jobs))):
            g, sample = self._jobs.popleft()
            self._log_group(g, *sample)

    def on_event(self, t: float, kind: str, fields: Mapping[str, Any]) -> None:
        """One TextLog line: mode changes (INFO), guard events (WARN), other events (DEBUG)."""
        if self._closed:
            return
        rr = self.rr
        level = {"guard": "WARN", "mode": "INFO", "stop": "INFO"}.get(kind, "DEBUG")
        text = f"{kind}: " + ", ".join(f"{k}={v}" for k, v in fields.items())
        self.rec.set_time(TIMELINE, duration=float(t))
        self._log("events", rr.TextLog(text, level=level))

    def close(self) -> None:
        """Log what is pending, flush and disconnect (the .rrd is complete after this)."""
        if self._closed:
            return
        while self._jobs:
            g, sample = self._jobs.popleft()
            self._log_group(g, *sample)
        self._closed = True
        self.rec.flush()
        if self.own_sink:
            self.rec.disconnect()

    def __enter__(self) -> "RerunView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def samples(self) -> int:
        return self._samples

    # --- logging groups ------------------------------------------------------------------------

    def _log_group(self, g: int, t: float, row: Mapping[str, Any]) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time(TIMELINE, duration=t)
        if g == 0:
            p = (_f(row, "px"), _f(row, "py"), _f(row, "pz"))
            att = (_f(row, "roll"), _f(row, "pitch"), _f(row, "yaw"))
            if all_finite(*p, *att):
                w, x, y, z = quat_from_euler(*att)
                self._log("world/vehicle", rr.Transform3D(translation=p, quaternion=rr.Quaternion(xyzw=[x, y, z, w])))
                self._trail.append(p)
            r = (_f(row, "rx"), _f(row, "ry"), _f(row, "rz"))
            if all_finite(*r):
                self._log("world/reference", rr.Points3D([r]))
            rho = (_f(row, "rho_x"), _f(row, "rho_y"), _f(row, "rho_z"))
            if all_finite(*rho):
                self._log("world/prediction", rr.Points3D([rho]))
        elif g == 1:
            for a in "xyz":
                m, r = _f(row, "p" + a), _f(row, "r" + a)
                if math.isfinite(m) or math.isfinite(r):
                    self._log(f"plots/position/{a}", rr.Scalars([m, r]))
        elif g == 2:
            err = _f(row, "err_m")
            if math.isfinite(err):
                self._log("plots/error", rr.Scalars(err))
            for i, a in enumerate("pqr"):
                cmd, meas = _f(row, "u_" + a), _f(row, a + "_meas")
                if math.isfinite(cmd) or math.isfinite(meas):
                    lim = self.rate_limits[i]
                    self._log(f"plots/rates/{a}", rr.Scalars([cmd, meas, lim, -lim]))
        else:
            thrust = _f(row, "u_thrust_n")
            if math.isfinite(thrust):
                self._log("plots/thrust/newton", rr.Scalars([thrust, *self.thrust_range]))
                self._log("plots/thrust/normalized", rr.Scalars(_f(row, "throttle")))
            c = _f(row, "compute_us")
            if math.isfinite(c):
                self._log("plots/timing/compute_us", rr.Scalars(c))
            lat, jit = _f(row, "latency_ms"), _f(row, "jitter_ms")
            if math.isfinite(lat) or math.isfinite(jit):
                self._log("plots/timing/latency_ms", rr.Scalars([lat, jit]))
            c2s = _f(row, "capture_to_send_ms")  # the pose's capture (mocap: its exposure) to the command's send
            if math.isfinite(c2s):
                self._log("plots/timing/capture_to_command_ms", rr.Scalars(c2s))
            self._g3 += 1
            if len(self._trail) > 1 and self._g3 % 5 == 1:
                self._log("world/trail", rr.LineStrips3D([list(self._trail)], colors=[(60, 200, 60)], radii=[0.008]))
