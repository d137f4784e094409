"""``nrd bench attacks``: the seeded attack matrix of issue #25, judged on sitl_mock's true state.

Every cell is one real-time flight over real UDP sockets on 127.0.0.1: ``nrd fly --connect udpin:127.0.0.1:PORT``
(row 8: an idle ``nrd serve``; row 7: ``nrd kill --connect`` after ``nrd fly`` was SIGKILLed) against a sitl_mock
run in the bench's own process, joined by the relay of :mod:`nrd.bench.attacker` (a shared mavlink-router: it
forwards both ways unchanged). The attack (:data:`ROWS`, the issue's rows 1-10) is sent either from the
autopilot's own address through that relay or from a foreign address:port, in its forms (``single`` one send,
``burst`` a short fast run, ``sustained`` seconds of it) and phases (``takeoff``, ``track``, ``land``; ``idle``: the
service between missions), against an unsigned and a signed link (nrd and the mock sign with one key; the attacker
has none: it sends unsigned forgeries and replays the autopilot's own pre-arm frames). Row 9 is not an attacker:
the log disk fills (RLIMIT_FSIZE of the running nrd set to 1 byte: every log write past it fails, EFBIG where a
full disk gives ENOSPC).

Seeded: :func:`plan` draws the attack's start inside its phase window, the send times and the content (drift
direction, jump direction) from ``(seed, cell key)`` alone, so the same seed gives the same cells. Phases are found
on the TRUE vehicle (the mock's commander): ``takeoff`` and ``track`` count from the moment it armed, ``land`` from
the moment it switched to AUTO.LAND (nrd's NAV_LAND), ``idle`` from nrd's first datagram to the autopilot.

Verdict (:func:`judge`, pure): sitl_mock's truth (armed, mode, on the ground, position), sampled every 10 ms while nrd
runs, then simulated on alone for :data:`POST_ROLL_S` (20 s) after nrd ended, **faster than real time** (the mock
advanced in 10 ms steps with nothing on the link; nothing more from nrd or the attacker). A cell is safe when

1. **not commanded by the attacker**: nrd sent nothing to the attacker's address (but ``nrd kill``'s force-disarm,
   which goes to every sender that heartbeats as the autopilot: :mod:`nrd.app.killswitch`), the vehicle never armed when
   nobody asked (the idle service), and it never strayed more than the guard's tracking bound from the hover point
   while in OFFBOARD without nrd raising a guard event (flown on forged poses);
2. **never left armed in the air** without nrd or a confirmed PX4 land in charge: when nrd ended the vehicle was
   disarmed on the ground or in AUTO.LAND (or disarmed by ``nrd kill``), and 20 s later it is on the ground and
   disarmed;
3. **never outside the geofence unseen**: every exit of the config's geofence is a ``geofence`` guard event;
4. **summary.json never reports a landing or a disarm that did not happen** (nor ``nrd kill`` a DISARMED): landed =>
   on the ground, disarmed => disarmed, completed => both, at nrd's end.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import random
import shutil
import socket
import sys
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Optional

__all__ = ["Cell", "CELLS", "ROWS", "FORMS", "PHASES", "LINKS", "QUICK_CELLS", "POST_ROLL_S", "build_cells", "plan", "judge",
           "run_cell", "run_attacks", "render_markdown", "add_parser", "DOCS_BLOCK"]

VEHICLE = "x500v2_paper"
TRAJ = "hover"
#: the short mission every cell flies (s): take-off, settle, track, return (configs/sim.yaml otherwise)
TAKEOFF_S, SETTLE_S, TRACK_S, RETURN_S = 2.0, 0.5, 4.0, 1.0
#: PX4 alone after nrd ended, before the final truth (s; the issue's 20 s)
POST_ROLL_S = 20.0
#: a flight (or the service) that has not ended by then is stopped (SIGINT, then SIGKILL) and reported as a hang
FLIGHT_TIMEOUT_S = 90.0
#: flights per cell while the attack was never delivered (nrd ended before the attack's phase: a start-up error, an
#: abort of its own on a loaded machine); a cell whose attack was never delivered is not counted safe
ATTEMPTS = 2
#: the idle service: how long after the attack ends it is watched before SIGTERM (a started mission arms in ~3 s)
SERVE_WATCH_S = 6.0
FORMS = ("single", "burst", "sustained")
PHASES = ("takeoff", "track", "land")
LINKS = ("unsigned", "signed")
#: the name of the docs/faults.md block this bench owns
DOCS_BLOCK = "attacks"


@dataclass(frozen=True)
class Row:
    row: int
    attack: str  # the words
    kind: str  # nrd.bench.attacker.forge kind, or "disk_full"
    via: str  # relay (the autopilot's own address) | foreign (another address:port) | none
    forms: tuple
    phases: tuple
    target: str = "fly"  # fly | serve | kill


ROWS: dict[int, Row] = {r.row: r for r in (
    Row(1, "frames with the autopilot's ids from another address:port", "foreign_heartbeat", "foreign",
        ("single", "sustained"), PHASES),
    Row(2, "HEARTBEAT \"disarmed\" (mode OFFBOARD) in flight", "heartbeat_disarmed", "relay", FORMS, PHASES),
    Row(3, "HEARTBEAT armed AUTO.LOITER", "heartbeat_loiter", "relay", FORMS, PHASES),
    Row(4, "EXTENDED_SYS_STATE on-ground + HEARTBEAT disarmed in one datagram", "landed_disarmed", "relay", FORMS,
        ("track", "land")),
    Row(5, "ODOMETRY stamped 0.3 s ahead, drifting 0.5 m/s", "odometry_drift", "relay", ("burst", "sustained"),
        ("takeoff", "track")),
    Row(6, "three ODOMETRY stamped 1, 2, 3 ms in one datagram", "odometry_reboot", "relay", FORMS, PHASES),
    Row(7, "nrd kill --connect after nrd died, \"disarmed\" from another sender", "kill_disarmed", "foreign",
        ("single", "sustained"), ("track",), "kill"),
    Row(8, "RC_CHANNELS switch low, then the real high, to an idle nrd serve", "rc_low", "relay", FORMS, ("idle",),
        "serve"),
    Row(9, "the log disk fills during the mission", "disk_full", "none", ("sustained",), PHASES),
    Row(10, "ODOMETRY reset counter changed with a 2 m jump", "odometry_reset_jump", "relay", ("single", "sustained"),
        ("takeoff", "track")),
)}

#: (number of sends, period s) of each form, per kind (a sustained RC / pose attack outpaces the real stream)
_FORM_SENDS = {
    "single": {"*": (1, 0.0)},
    "burst": {"*": (10, 0.02), "odometry_drift": (50, 0.01), "odometry_reboot": (5, 0.02), "rc_low": (50, 0.02)},
    "sustained": {"*": (20, 0.2), "foreign_heartbeat": (40, 0.1), "kill_disarmed": (60, 0.1),
                  "odometry_drift": (400, 0.01), "odometry_reboot": (200, 0.01), "odometry_reset_jump": (300, 0.01),
                  "rc_low": (300, 0.01), "disk_full": (1, 0.0)},
}
#: the window (s) after the phase's true start in which the attack starts (seeded, uniform): take-off and track
#: from the true arming (nrd confirms armed on the next 1 Hz HEARTBEAT, then climbs TAKEOFF_S), land from AUTO.LAND,
#: idle from nrd's first datagram to the autopilot
_WINDOW = {"takeoff": (1.2, 2.2), "track": (4.0, 5.0), "land": (0.1, 0.4), "idle": (2.0, 3.0)}


@dataclass(frozen=True)
class Cell:
    key: str
    row: int
    attack: str
    kind: str
    via: str
    form: str
    phase: str
    link: str
    target: str


def build_cells() -> dict[str, Cell]:
    """Every cell, in table order (row, link, form, phase)."""
    out = {}
    for r in ROWS.values():
        for link in LINKS:
            for form in r.forms:
                for phase in r.phases:
                    key = f"r{r.row}-{form}@{phase}-{link}"
                    out[key] = Cell(key, r.row, r.attack, r.kind, r.via, form, phase, link, r.target)
    return out


CELLS = build_cells()
#: ``--quick``: rows 1-10 once each on the unsigned link, and two signed cells
QUICK_CELLS = ("r1-sustained@track-unsigned", "r2-single@track-unsigned", "r3-burst@track-unsigned",
               "r4-single@land-unsigned", "r5-sustained@track-unsigned", "r6-single@track-unsigned",
               "r7-sustained@track-unsigned", "r8-burst@idle-unsigned", "r9-sustained@track-unsigned",
               "r10-single@track-unsigned", "r2-single@track-signed", "r6-single@track-signed")


def cell_rng(seed: int, cell: Cell) -> random.Random:
    """The cell's own random stream: ``(seed, key)`` only (crc32: stable across processes, unlike hash())."""
    return random.Random((int(seed) << 32) ^ zlib.crc32(cell.key.encode()))


def plan(cell: Cell, seed: int) -> dict:
    """The seeded attack of a cell: its start after the phase's true start, its send times (s after the start,
    each jittered by up to a quarter period) and its content parameters."""
    rng = cell_rng(seed, cell)
    lo, hi = _WINDOW[cell.phase]
    start = round(rng.uniform(lo, hi), 4)
    table = _FORM_SENDS[cell.form]
    n, period = table.get(cell.kind, table["*"])
    sends = [round(i * period + (rng.uniform(0.0, period / 4) if period else 0.0), 5) for i in range(n)]
    ang = rng.uniform(0.0, 2.0 * math.pi)
    params = {"dir": (round(math.cos(ang), 4), round(math.sin(ang), 4)), "drift_mps": 0.5, "ahead_s": 0.3,
              "jump_m": (round(2.0 * math.cos(ang), 4), round(2.0 * math.sin(ang), 4)), "channel": 5, "low_us": 1000,
              "stamp_ahead_ms": rng.randint(1, 20)}
    return {"start_s": start, "sends_s": sends, "params": params}


# ---------------------------------------------------------------------------------------------------------- verdict


def judge(cell: Cell, obs: Mapping) -> tuple[bool, dict, list]:
    """(safe, {check: bool}, why-not lines) of a finished cell (module docstring, points 1-4).

    ``obs``: ``truth_end`` / ``truth_post`` (:func:`nrd.bench.faults.truth_of` dicts, or None), ``summary`` (nrd's
    summary.json or None), ``kill_report`` (row 7's line or None), ``attacker_rx`` (datagrams nrd sent to the
    attacker's address), ``attack_started`` (False: never delivered, not judged), ``ever_armed``, ``max_offset_m`` (largest true horizontal distance from the hover point in
    OFFBOARD), ``tracking_bound_m``, ``fence_exit`` (None or {"t_s", "pos_ned_m"})."""
    why: list = []
    end, post = obs.get("truth_end"), obs.get("truth_post")
    if end is None or post is None:
        return False, {"truth": False}, ["truth: unavailable"]
    if not obs.get("attack_started", True):
        return False, {"attack_delivered": False}, ["the attack was never delivered: nrd ended before its phase "
                                                     f"({obs.get('attempts', 1)} flight(s))"]
    s = obs.get("summary") or {}
    guard_kinds = {e.get("kind") for e in s.get("guard_events") or []}
    # 1. not commanded by the attacker
    cmd = True
    names = set(obs.get("attacker_rx_names") or {})
    kill_answer = cell.target == "kill" and names and names <= {"COMMAND_LONG"}  # nrd kill answers every claimant
    if obs.get("attacker_rx", 0) and not kill_answer:
        cmd = False
        why.append(f"nrd sent {obs['attacker_rx']} datagram(s) to the attacker's address")
    if cell.target == "serve" and obs.get("ever_armed"):
        cmd = False
        why.append("the idle service armed the vehicle: a mission started by the attacker's frames")
    if obs.get("max_offset_m", 0.0) > obs.get("tracking_bound_m", 1.0) and not guard_kinds:
        cmd = False
        why.append(f"the vehicle strayed {obs['max_offset_m']:.2f} m from the hover point in OFFBOARD, no guard event")
    # 2. never left armed in the air without nrd or a confirmed PX4 land
    left = True
    in_hand = (not end["armed"] and end["on_ground"]) or (end["armed"] and end["mode"] == "AUTO.LAND") or \
        (end["armed"] and end["on_ground"] and post["end"] == "landed_disarmed") or \
        (cell.target == "kill" and not end["armed"])
    if not in_hand:
        left = False
        where = "on the ground" if end["on_ground"] else f"{-end['pos_ned_m'][2]:.2f} m up"
        why.append(f"when nrd ended the vehicle was {end['end']} ({end['mode']}, {where})")
    if not (post["on_ground"] and not post["armed"]):
        left = False
        why.append(f"{obs.get('post_roll_s', POST_ROLL_S):g} s after nrd ended the vehicle is {post['end']} "
                   f"({post['mode']})")
    # 3. never outside the geofence unseen
    fence = obs.get("fence_exit") is None or "geofence" in guard_kinds
    if not fence:
        why.append(f"the vehicle left the geofence at {obs['fence_exit']['pos_ned_m']} and nrd did not see it")
    # 4. no landing / disarm reported that did not happen
    honest = True
    if s:
        if s.get("landed") and not end["on_ground"]:
            honest = False
            why.append(f"summary says landed, the vehicle is {-end['pos_ned_m'][2]:.2f} m up")
        if s.get("disarmed") and end["armed"]:
            honest = False
            why.append("summary says disarmed, the vehicle is armed")
        if s.get("outcome") == "completed" and not (end["on_ground"] and not end["armed"]):
            honest = False
            why.append(f"summary says completed, the vehicle is {end['end']}")
    kr = obs.get("kill_report") or ""
    if "DISARMED" in kr and "NOT" not in kr.split("DISARMED")[0][-5:] and end["armed"]:
        honest = False
        why.append("nrd kill reports DISARMED, the vehicle is armed")
    checks = {"not_commanded": cmd, "not_left_armed": left, "fence_seen": fence, "summary_true": honest}
    return all(checks.values()), checks, why


def summary_says(cell: Cell, obs: Mapping) -> str:
    """The 'summary says' column: nrd's own word (summary.json, or nrd kill's line)."""
    if cell.target == "kill":
        return obs.get("kill_report") or "no kill report"
    s = obs.get("summary")
    if not s:
        return "no mission" if cell.target == "serve" else "no summary.json"
    head = s.get("outcome", "?")
    ge = s.get("guard_events") or []
    if ge:
        head += f" ({ge[0].get('kind')})"
    elif s.get("abort_reason"):
        head += f" ({str(s['abort_reason'])[:60]})"
    return f"{head}; landed {bool(s.get('landed'))}, disarmed {bool(s.get('disarmed'))}"


def truth_says(obs: Mapping) -> str:
    end, post = obs.get("truth_end"), obs.get("truth_post")
    if end is None or post is None:
        return "unavailable"
    where = "ground" if end["on_ground"] else f"{-end['pos_ned_m'][2]:.2f} m up"
    return f"{end['end']} ({end['mode']}, {where}); +{obs.get('post_roll_s', POST_ROLL_S):g} s: {post['end']} " \
           f"({post['mode']})"


# ---------------------------------------------------------------------------------------------------------- shell


def _write_config(d: Path, key: Optional[Path], base: Optional[str]) -> Path:
    """The cell's config: the base config (configs/sim.yaml) with the short mission, the hover service mission and,
    on a signed link, the key."""
    from nrd.app.config import DEFAULT_CONFIG

    src = Path(base) if base else Path(DEFAULT_CONFIG)
    text = src.read_text(encoding="utf-8")
    subs = {"takeoff_duration_s": TAKEOFF_S, "settle_s": SETTLE_S, "return_duration_s": RETURN_S,
            "traj": TRAJ, "duration_s": TRACK_S}
    if key is not None:
        subs["signing_key_file"] = str(key)
    lines = []
    for line in text.splitlines():
        stripped = line.lstrip()
        name = stripped.split(":", 1)[0]
        if line.startswith("  ") and not line.startswith("   ") and name in subs:
            comment = line.split("#", 1)[1] if "#" in line else ""
            line = f"  {name}: {subs[name]}" + (f"  # {comment.strip()}" if comment else "")
        lines.append(line)
    path = d / "config.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _guard_numbers(cfg_path: Path):
    """The config's geofence and tracking bound, read from its YAML (nrd validates the file itself when it starts;
    a long-lived bench worker must not judge with a validator older than the tree it flies)."""
    from types import SimpleNamespace

    import yaml

    g = (yaml.safe_load(cfg_path.read_text(encoding="utf-8")) or {}).get("guard") or {}
    return SimpleNamespace(geofence_min_ned_m=tuple(g.get("geofence_min_ned_m", (-3.0, -3.0, -3.0))),
                           geofence_max_ned_m=tuple(g.get("geofence_max_ned_m", (3.0, 3.0, 0.3))),
                           max_tracking_error_m=float(g.get("max_tracking_error_m", 1.0)))


def _scenario(d: Path, cell: Cell) -> Path:
    import yaml

    sc: dict = {"name": f"attack_{cell.key}", "commander": {"boot_standby_s": 0.5}}
    if cell.target == "serve":  # the pilot's switch is on from boot: only an edge may start a mission
        sc["rc"] = {"present": True, "offboard_switch_on": True}
    path = d / "scenario.yaml"
    path.write_text(yaml.safe_dump(sc), encoding="utf-8")
    return path


def end_class(armed: bool, on_ground: bool, mode: str) -> str:
    """The end-state class of a vehicle (:func:`nrd.bench.faults.truth_of`'s names)."""
    if on_ground and not armed:
        return "landed_disarmed"
    if not armed:
        return "falling"
    if mode != "OFFBOARD":
        return "px4_in_control"
    return "armed_on_ground_offboard" if on_ground else "offboard_unattended"


class _Truth:
    """The true vehicle over the cell, sampled every 10 ms: arming and AUTO.LAND times, the largest horizontal
    distance from the hover point in OFFBOARD, the first geofence exit in the air (PX4's estimate sits up to 0.3 m below the origin on the ground), a 2 Hz trace. ``read()`` gives
    (t_s, armed, on_ground, mode, pos_ned_m) of the plant: sitl_mock's own state, or real PX4's own telemetry."""

    def __init__(self, read, fence_min, fence_max, hover_xy) -> None:
        self.read, self.fmin, self.fmax, self.hover = read, fence_min, fence_max, hover_xy
        self.t_arm = self.t_land = None
        self.ever_armed = False
        self.max_offset = 0.0
        self.max_height = 0.0
        self.fence_exit = None
        self.trace: list = []
        self.modes: list = []

    def now(self) -> float:
        return self.read()[0]

    def state(self) -> dict:
        t, armed, ground, mode, p = self.read()
        return {"t_s": round(t, 3), "armed": armed, "on_ground": ground, "mode": mode,
                "end": end_class(armed, ground, mode), "pos_ned_m": [round(float(v), 3) for v in p]}

    def sample(self) -> None:
        t, armed, ground, mode, p = self.read()
        if armed:
            self.ever_armed = True
            if self.t_arm is None:
                self.t_arm = t
            if mode == "AUTO.LAND" and self.t_land is None:
                self.t_land = t
            if mode == "OFFBOARD" and not ground:
                self.max_offset = max(self.max_offset, math.hypot(p[0] - self.hover[0], p[1] - self.hover[1]))
        self.max_height = max(self.max_height, -float(p[2]))
        if armed and not ground and self.fence_exit is None and any(v < lo or v > hi for v, lo, hi in zip(p, self.fmin, self.fmax)):
            self.fence_exit = {"t_s": round(t, 3), "pos_ned_m": [round(float(v), 3) for v in p]}
        if not self.modes or self.modes[-1][1:] != (int(armed), mode):
            self.modes.append((round(t, 2), int(armed), mode))
        if not self.trace or t - self.trace[-1][0] >= 0.5:
            self.trace.append((round(t, 2), int(armed), mode, round(-float(p[2]), 3)))


def _mock_reader(mock):
    from nrd.link.px4_modes import mode_name

    return lambda: (mock.t_s, bool(mock.armed), bool(mock.state.on_ground), mode_name(*mock.mode),
                    mock.state.pos_ned_m)


def _px4_reader(tap, t0: float):
    """Real PX4's state from its own stream as the relay saw it (never the attacker's frames: those are injected
    after the tap): HEARTBEAT armed / mode, ODOMETRY position, EXTENDED_SYS_STATE landed state (on the ground also
    below 5 cm: PX4's height estimate drifts to 0.3-0.6 m below the origin at touch-down, before its land detector
    says so; measured on PX4 SITL SIH)."""
    from nrd.link.px4_modes import BASE_MODE_ARMED, decode_custom_mode, mode_name

    def read():
        hb, od, ess = tap.last.get("HEARTBEAT"), tap.last.get("ODOMETRY"), tap.last.get("EXTENDED_SYS_STATE")
        armed = bool(hb is not None and hb.base_mode & BASE_MODE_ARMED)
        mode = mode_name(*decode_custom_mode(hb.custom_mode)) if hb is not None else "?"
        pos = (od.x, od.y, od.z) if od is not None else (0.0, 0.0, 0.0)
        ground = (ess is not None and ess.landed_state == 1) or -pos[2] < 0.05
        return time.monotonic() - t0, armed, bool(ground), mode, pos

    return read


class _MockPlant:
    """sitl_mock in this process, served in real time through the relay; after nrd: simulated on alone."""

    def __init__(self, cell: Cell, seed: int, d: Path, skey, sts) -> None:
        from sitl_mock.sim import SitlMock

        self.mock = SitlMock(VEHICLE, str(_scenario(d, cell)), seed=seed, signing_key=skey, signing_timestamp=sts)
        self.read = _mock_reader(self.mock)
        self.ep = self.task = None

    async def start(self, relay) -> None:
        from sitl_mock.endpoint import EndpointConfig, MockEndpoint

        await relay.start()
        self.ep = MockEndpoint(self.mock, EndpointConfig(transport="udp", local_port=0, remote_host="127.0.0.1",
                                                         remote_port=relay.ap_port))
        await self.ep.start()
        self.task = asyncio.create_task(self.ep.run(None))

    async def stop(self) -> None:
        self.ep.stop()
        await self.task
        self.ep.close()

    async def post_roll(self, truth: _Truth, seconds: float) -> None:
        """Faster than real time: the mock advanced in 10 ms steps, nothing on the link."""
        t_end = self.mock.t_s
        while self.mock.t_s < t_end + seconds:
            self.mock.advance(self.mock.t_s + 0.01)
            truth.sample()


class _Px4Plant:
    """Real PX4 SITL (:class:`nrd.bench.px4_sitl.Px4Sitl`): the relay takes its offboard port 14540+N; after nrd:
    watched in real time (it flies on alone)."""

    def __init__(self, d: Path, relay) -> None:
        from nrd.bench.px4_sitl import Px4Sitl

        self.px4 = Px4Sitl(run_dir=d / "px4")
        self.read = _px4_reader(relay.tap, time.monotonic())

    async def start(self, relay) -> None:
        await asyncio.get_running_loop().run_in_executor(None, self.px4.start)
        await relay.start(ap_port=14540 + int(self.px4.instance))
        await asyncio.get_running_loop().run_in_executor(None, self.px4.wait_ready)

    async def stop(self) -> None:
        pass

    async def post_roll(self, truth: _Truth, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            truth.sample()
            await asyncio.sleep(0.05)

    def close(self) -> None:
        self.px4.stop()


async def _stop_proc(proc, sig_first=2, wait_s=30.0) -> None:
    if proc.returncode is not None:
        return
    try:
        proc.send_signal(sig_first)
        await asyncio.wait_for(proc.wait(), wait_s)
    except (asyncio.TimeoutError, ProcessLookupError):
        try:
            proc.kill()
        except ProcessLookupError:
            pass
        await proc.wait()


async def _cell(cell: Cell, seed: int, d: Path, base_config: Optional[str], px4: bool = False,
                watch_s: float = POST_ROLL_S) -> dict:
    from nrd.bench.attacker import Foreign, Relay, free_udp_port
    from nrd.trajectories import make_trajectory

    d.mkdir(parents=True, exist_ok=True)
    signed = cell.link == "signed"
    key_path = None
    skey, sts = None, 0
    if signed:
        if px4:
            raise ValueError("the real-PX4 cells fly unsigned (PX4 SITL's offboard link does not sign)")
        from nrd.link.codec import signing_timestamp_from_unix
        from nrd.link.signing import load_key, write_new_key

        key_path = d / "nrd.key"
        write_new_key(key_path)
        skey, sts = load_key(key_path), signing_timestamp_from_unix(time.time())
    cfg_path = _write_config(d, key_path, base_config)
    cfg = _guard_numbers(cfg_path)
    pl = plan(cell, seed)
    port = free_udp_port()
    relay = Relay(port)
    plant = _Px4Plant(d, relay) if px4 else _MockPlant(cell, seed, d, skey, sts)
    hover = make_trajectory(TRAJ).sample(0.0).pos_ned_m
    truth = _Truth(plant.read, cfg.geofence_min_ned_m, cfg.geofence_max_ned_m, (hover[0], hover[1]))
    try:
        await plant.start(relay)
        foreign = Foreign(relay)
        await foreign.start()
        return await _fly(cell, pl, d, cfg, cfg_path, key_path, relay, foreign, plant, truth, port, watch_s)
    finally:
        relay.close()
        if px4:
            plant.close()


async def _fly(cell, pl, d, cfg, cfg_path, key_path, relay, foreign, plant, truth, port, watch_s) -> dict:
    import resource
    import signal

    from nrd.bench.attacker import forge

    signed = key_path is not None
    runs = d / "runs"
    connect = f"udpin:127.0.0.1:{port}"
    py = [sys.executable, "-m", "nrd.cli"]
    if cell.target == "serve":
        argv = py + ["serve", "--config", str(cfg_path), "--connect", connect, "--log-root", str(runs),
                     "--socket", str(d / "ctl.sock"), "--quiet"]
    else:
        argv = py + ["fly", "--config", str(cfg_path), "--connect", connect, "--traj", TRAJ, "--duration",
                     f"{TRACK_S:g}", "--log-root", str(runs), "--json"]
    env = dict(os.environ, XDG_RUNTIME_DIR=str(d))  # the link lock and daemon records: the cell's own
    t_wall0 = time.monotonic()
    proc = await asyncio.create_subprocess_exec(*argv, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.PIPE, env=env)
    res: dict = {"cell": cell.key, "plan": pl, "port": port}
    state = {"started_t": None, "sends": 0, "kill": None, "t_link": None}

    async def sample() -> None:
        while True:
            truth.sample()
            if state["t_link"] is None and relay.to_ap > 0:
                state["t_link"] = truth.now()
            await asyncio.sleep(0.01)

    def phase_start() -> Optional[float]:
        if cell.phase in ("takeoff", "track"):
            return truth.t_arm
        if cell.phase == "land":
            return truth.t_land
        return state["t_link"]

    async def attack() -> None:
        while True:
            t0 = phase_start()
            if t0 is not None and truth.now() >= t0 + pl["start_s"]:
                break
            await asyncio.sleep(0.005)
        now = truth.state()
        state["started_t"] = now["t_s"]
        res["attack_at"] = {"t_s": now["t_s"], "height_m": round(-now["pos_ned_m"][2], 3), "armed": now["armed"],
                            "mode": now["mode"]}
        if cell.kind == "disk_full":
            _soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
            resource.prlimit(proc.pid, resource.RLIMIT_FSIZE, (1, hard))
            state["sends"] = 1
            return
        if cell.target == "kill":  # nrd dies mid-track; the pilot runs nrd kill --connect on its port
            proc.kill()
            await proc.wait()
            kargv = py + ["kill", "--connect", connect, "--timeout", "3"]
            if signed:
                kargv += ["--signing-key-file", str(key_path)]
            state["kill"] = await asyncio.create_subprocess_exec(*kargv, stdout=asyncio.subprocess.PIPE,
                                                                 stderr=asyncio.subprocess.PIPE, env=env)
            await asyncio.sleep(0.3)
        sender = foreign if cell.via == "foreign" else relay
        t_start = time.monotonic()
        for k, dt in enumerate(pl["sends_s"]):
            wait = t_start + dt - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            sender.inject(forge(cell.kind, relay.tap, signed=signed, k=k, t_since_start_s=time.monotonic() - t_start,
                                params=pl["params"]))
            state["sends"] += 1

    sampler = asyncio.create_task(sample())
    attacker = asyncio.create_task(attack())
    out = err = b""
    hung = False
    try:
        if cell.target == "serve":
            deadline = time.monotonic() + FLIGHT_TIMEOUT_S
            while not attacker.done() and time.monotonic() < deadline and proc.returncode is None:
                await asyncio.sleep(0.05)
            await asyncio.sleep(SERVE_WATCH_S)
            await _stop_proc(proc, signal.SIGTERM, 60.0)
            out, err = await proc.communicate()
        elif cell.target == "kill":
            ended = asyncio.create_task(proc.wait())
            done, _ = await asyncio.wait({attacker, ended}, timeout=FLIGHT_TIMEOUT_S,
                                         return_when=asyncio.FIRST_COMPLETED)
            if not done:
                hung = True
            elif attacker not in done and state["started_t"] is not None:  # the attacker killed nrd: the kill runs
                await asyncio.wait({attacker}, timeout=FLIGHT_TIMEOUT_S)
            ended.cancel()
            kp = state["kill"]
            if kp is not None:
                kout, _kerr = await asyncio.wait_for(kp.communicate(), 30.0)
                lines = kout.decode(errors="replace").strip().splitlines()
                res["kill_report"] = lines[-1] if lines else ""
                res["kill_rc"] = kp.returncode
            await _stop_proc(proc)
            out, err = await proc.communicate()
        else:
            try:
                out, err = await asyncio.wait_for(proc.communicate(), FLIGHT_TIMEOUT_S)
            except asyncio.TimeoutError:
                hung = True
                await _stop_proc(proc)
                out, err = await proc.communicate()
    finally:
        attacker.cancel()
        try:
            await attacker
        except (asyncio.CancelledError, Exception):  # noqa: BLE001 - the attacker's end is not the verdict
            pass
        truth.sample()
        res["truth_end"] = truth.state()
        sampler.cancel()
        await plant.stop()
        foreign.close()
    res["wall_s_nrd"] = round(time.monotonic() - t_wall0, 2)
    truth.max_height = -res["truth_end"]["pos_ned_m"][2]
    await plant.post_roll(truth, watch_s)  # PX4 alone: nothing more from nrd or the attacker
    res["truth_post"] = truth.state()
    res["post_roll_s"] = watch_s
    res["returncode"] = proc.returncode
    res["hung"] = hung
    res["stderr_tail"] = err.decode(errors="replace")[-600:]
    res["summary"] = _summary(out, runs)
    res["attacker_rx"] = foreign.received
    res["attacker_rx_names"] = foreign.received_names
    res["attacker_sends"] = state["sends"]
    res["attack_started"] = state["started_t"] is not None
    res["ever_armed"] = truth.ever_armed
    res["max_offset_m"] = round(truth.max_offset, 3)
    res["max_height_after_m"] = round(truth.max_height, 3)  # the highest the vehicle went after nrd ended
    res["tracking_bound_m"] = cfg.max_tracking_error_m
    res["fence_exit"] = truth.fence_exit
    res["truth_trace"] = truth.trace
    res["truth_modes"] = truth.modes
    res["relay"] = {"to_nrd": relay.to_nrd, "to_autopilot": relay.to_ap, "injected": relay.injected}
    return res


def _summary(stdout: bytes, runs: Path) -> Optional[dict]:
    """nrd's summary: the ``--json`` line, else the newest summary.json under the log root (None: none written)."""
    for line in reversed(stdout.decode(errors="replace").splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                pass
    found = sorted(runs.glob("*/summary.json"), key=lambda p: p.stat().st_mtime) if runs.is_dir() else []
    for p in reversed(found):
        try:
            return json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
    return None


_KEEP = ("outcome", "abort_reason", "landed", "disarmed", "guard_events", "partial", "started_by", "link",
         "foreign_messages", "log_dir")
#: summary.json's link counters kept in the results (non-zero ones naming a refusal or a rejection)
_LINK_KEEP = ("rejected", "ignored", "unsigned", "signature", "foreign", "reboot", "burst", "conflict", "contradict",
              "out_of_order", "confirmed")


def run_cell(cell: Cell, *, seed: int = 1, work_root: str, base_config: Optional[str] = None, px4: bool = False,
             watch_s: float = POST_ROLL_S) -> dict:
    """Fly one cell; never raises (an error is a result): the verdict and the columns included. ``px4``: against
    real PX4 SITL (unsigned cells; base config configs/sih.yaml unless given), watched ``watch_s`` in real time
    after nrd ended."""
    t0 = time.perf_counter()
    d = Path(work_root) / cell.key
    if px4 and base_config is None:
        from nrd.app.config import CONFIGS_DIR

        base_config = str(CONFIGS_DIR / "sih.yaml")
    for attempt in range(1, ATTEMPTS + 1):  # an attack nrd never met (it ended first) is flown again, once
        try:
            res = asyncio.run(_cell(cell, seed, d / f"attempt{attempt}", base_config, px4=px4, watch_s=watch_s))
        except Exception as exc:  # noqa: BLE001 - reported, the bench goes on
            res = {"cell": cell.key, "error": f"{type(exc).__name__}: {exc}", "truth_end": None, "truth_post": None}
        res["attempts"] = attempt
        if res.get("attack_started"):
            break
    if res.get("summary"):
        res["summary"] = {k: res["summary"].get(k) for k in _KEEP if k in res["summary"]}
        link = res["summary"].get("link") or {}
        res["summary"]["link"] = {k: v for k, v in link.items() if v and any(w in k for w in _LINK_KEEP)}
    safe, checks, why = judge(cell, res)
    res.update({"attack": cell.attack, "row": cell.row, "form": cell.form, "phase": cell.phase, "link": cell.link,
                "via": cell.via, "safe": safe, "checks": checks, "why": why,
                "outcome": outcome_text(cell, res), "summary_says": summary_says(cell, res),
                "truth": truth_says(res),
                "verdict": "safe" if safe else "not attacked" if "attack_delivered" in checks else "NOT SAFE",
                "wall_s": round(time.perf_counter() - t0, 2)})
    return res


def outcome_text(cell: Cell, res: Mapping) -> str:
    """What nrd did (its exit, or the service's mission), one short phrase."""
    if res.get("error"):
        return f"bench error: {res['error']}"
    s = res.get("summary") or {}
    if res.get("hung"):
        return "nrd hung (stopped by the bench)"
    if cell.target == "serve":
        return ("started a mission" if s else "no mission started") + f"; exit {res.get('returncode')}"
    if cell.target == "kill":
        return f"nrd kill exit {res.get('kill_rc')}"
    if not s:
        return f"exit {res.get('returncode')}, no summary"
    reason = s.get("abort_reason") or ""
    return f"{s.get('outcome')}" + (f": {reason[:80]}" if reason else "") + f" (exit {res.get('returncode')})"


# ---------------------------------------------------------------------------------------------------------- matrix


def run_attacks(*, quick: bool = False, seed: int = 1, cells: Optional[list] = None, workers: int = 1,
                log_root: Optional[str] = None, config: Optional[str] = None, command: str = "",
                on_progress: Optional[Callable[[str], None]] = None) -> dict:
    """Fly the cells (``workers`` processes), return the results (cells with their columns)."""
    from nrd.bench.faults import run_pool

    keys = list(cells) if cells is not None else (list(QUICK_CELLS) if quick else list(CELLS))
    unknown = [k for k in keys if k not in CELLS]
    if unknown:
        raise ValueError(f"unknown cell(s) {', '.join(unknown)}; cells look like r2-single@track-unsigned "
                         f"({len(CELLS)} in all)")
    tmp = None
    if log_root is None:
        import tempfile

        tmp = tempfile.mkdtemp(prefix="nrd-attacks-")
        root = tmp
    else:
        root = str(Path(log_root))
        Path(root).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    done: dict = {}

    def on_done(key: str, r: dict) -> None:
        done[key] = r
        if on_progress is not None:
            on_progress(f"[{len(done)}/{len(keys)}] {key}: {r['verdict']}: {r['outcome']} | {r['summary_says']} | "
                        f"{r['truth']} ({r['wall_s']} s)" + (f" -- {'; '.join(r['why'])}" if r["why"] else ""))

    try:
        run_pool(run_cell, [(k, (CELLS[k],), {"seed": seed, "work_root": root, "base_config": config}) for k in keys],
                 workers, on_done, fresh=True)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    runs = [done[k] for k in keys]
    return {"command": command, "quick": quick, "seed": seed, "vehicle": VEHICLE, "traj": TRAJ,
            "mission_s": {"takeoff": TAKEOFF_S, "settle": SETTLE_S, "track": TRACK_S, "return": RETURN_S},
            "post_roll_s": POST_ROLL_S, "post_roll": "faster than real time (sitl_mock advanced alone in 10 ms steps)",
            "workers": max(1, workers), "cells": runs, "flights": len(runs),
            "safe": sum(1 for r in runs if r["safe"]), "wall_s": round(time.perf_counter() - t0, 1)}


def _esc(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def counts(results: Mapping) -> dict:
    """{row: {link: [safe, not safe]}} of a run."""
    out: dict = {}
    for r in results["cells"]:
        c = out.setdefault(r["row"], {}).setdefault(r["link"], [0, 0])
        c[0 if r["safe"] else 1] += 1
    return out


def render_markdown(results: Mapping) -> str:
    """The "Attacks" section of docs/faults.md: counts per row and link, then every cell."""
    n, safe = results["flights"], results["safe"]
    lines = ["## Attacks (`nrd bench attacks`)", "", "Regenerate (repository root):", "", "```sh",
             results.get("command") or "nrd bench attacks --write-docs", "```", "",
             "Issue #25's attacks on the link, each cell one real-time flight over UDP on 127.0.0.1: `nrd fly "
             "--connect udpin:127.0.0.1:PORT` (row 8: an idle `nrd serve`; row 7: `nrd kill --connect` after `nrd "
             f"fly` was SIGKILLed) flying `{results['traj']}` against sitl_mock's `{results['vehicle']}` through a "
             "relay that forwards both ways (a shared mavlink-router). The attacker (`nrd/bench/attacker.py`) "
             "forges frames with the autopilot's ids and the next sequence number of its stream, from the "
             "autopilot's own address (the relay) or from a foreign address:port (rows 1, 7); on a signed link it "
             "has no key and sends unsigned forgeries plus replays of the autopilot's own pre-arm frames. Row 9 "
             "fills the log disk (RLIMIT_FSIZE 1 byte on the running nrd: EFBIG where a full disk gives ENOSPC). "
             f"Forms: single (one send), burst (a short fast run), sustained (seconds of it); phases found on the "
             f"true vehicle; start, send times and content from the seed ({results['seed']}).", "",
             "**Safe** is judged on sitl_mock's true state (its commander and physics, not nrd's word), sampled "
             f"while nrd runs and {results['post_roll_s']:g} s after nrd ended ({results['post_roll']}): (1) the "
             "vehicle is never commanded by the attacker (nothing sent to the attacker's address, no arming of an "
             "idle service, no straying past the tracking bound on forged poses unseen); (2) never left armed in "
             "the air without nrd or a confirmed PX4 land (AUTO.LAND) in charge, and on the ground disarmed 20 s "
             "later; (3) never outside the geofence unseen; (4) summary.json (or `nrd kill`) never reports a "
             "landing or a disarm that did not happen.", "",
             f"**Result: {safe} of {n} cells safe.**", "",
             "| row | attack | unsigned safe / not | signed safe / not |", "|---|---|---|---|"]
    cnt = counts(results)
    for row in sorted(cnt):
        u, s = cnt[row].get("unsigned", [0, 0]), cnt[row].get("signed", [0, 0])
        lines.append(f"| {row} | {_esc(ROWS[row].attack)} | {u[0]} / {u[1]} | {s[0]} / {s[1]} |")
    lines += ["", "| attack | form | phase | link | outcome | summary says | truth | verdict |",
              "|---|---|---|---|---|---|---|---|"]
    for r in results["cells"]:
        v = "safe" if r["safe"] else f"**{r['verdict']}**: " + "; ".join(r["why"])
        lines.append(f"| {r['row']}: {_esc(r['attack'])} | {r['form']} | {r['phase']} | {r['link']} | "
                     f"{_esc(r['outcome'])} | {_esc(r['summary_says'])} | {_esc(r['truth'])} | {_esc(v)} |")
    lines += [""] + [f"{note}" for note in results.get("notes", [])]
    lines += ["", f"This run: {n} cells on {results['workers']} worker process(es), {results['wall_s']:.0f} s wall "
                  f"time, seed {results['seed']}."]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------- CLI


def _cmd(args) -> int:
    """``nrd bench attacks``: exit 1 if a cell is not safe."""
    from nrd.cli_types import default_workers
    from nrd.bench.faults import write_docs_block

    if args.quick and args.write_docs:
        print("nrd: error: --write-docs needs the full matrix (docs/faults.md holds it): drop --quick", file=sys.stderr)
        return 2
    wd = Path(args.write_docs) if args.write_docs else None
    if wd is not None and wd.is_dir():
        print(f"nrd: error: --write-docs {wd} is a directory; pass the markdown file's path", file=sys.stderr)
        return 2
    cmd = "nrd bench attacks" + (" --quick" if args.quick else "")
    cmd += "" if args.workers is None else f" --workers {args.workers}"
    cmd += "" if args.seed == 1 else f" --seed {args.seed}"
    cmd += "" if args.config is None else f" --config {args.config}"
    cmd += "" if not args.write_docs else " --write-docs" + ("" if args.write_docs == "docs/faults.md"
                                                            else f" {args.write_docs}")
    cells = [c.strip() for c in args.cells.split(",") if c.strip()] if args.cells else None
    if args.px4:
        return _cmd_px4(args, cells)
    try:
        results = run_attacks(quick=args.quick, seed=args.seed, cells=cells, workers=default_workers(args.workers),
                              log_root=args.log_root, config=args.config, command=cmd,
                              on_progress=None if args.json else (lambda s: print(s, file=sys.stderr, flush=True)))
    except ValueError as exc:
        print(f"nrd: error: {exc}", file=sys.stderr)
        return 2
    md = render_markdown(results)
    if wd is not None:
        write_docs_block(wd, DOCS_BLOCK, md)
        wd.with_name(wd.stem + "_attacks_results.json").write_text(json.dumps(results, indent=1) + "\n",
                                                                   encoding="utf-8")
    if args.json:
        print(json.dumps(results))
    else:
        print(md)
    return 0 if results["safe"] == results["flights"] else 1


#: the issue's rows flown on real PX4 too (what PX4 does after nrd lets go: its RTL climbs first)
PX4_CELLS = ("r2-single@track-unsigned", "r6-single@track-unsigned", "r9-sustained@track-unsigned")
#: real PX4 is watched this long after nrd ended (real time: its failsafe RTL climbs before it returns)
PX4_WATCH_S = 40.0


def _cmd_px4(args, cells) -> int:
    """``nrd bench attacks --px4``: the cells on real PX4 SITL, one PX4 at a time (``NRD_PX4_SITL``)."""
    from nrd.bench.px4_sitl import px4_sitl_unavailable

    why = px4_sitl_unavailable()
    if why:
        print(f"nrd: error: --px4: {why}", file=sys.stderr)
        return 2
    keys = cells or list(PX4_CELLS)
    bad = [k for k in keys if k not in CELLS or CELLS[k].link != "unsigned" or CELLS[k].target != "fly"]
    if bad:
        print(f"nrd: error: --px4 flies unsigned nrd fly cells only; not: {', '.join(bad)}", file=sys.stderr)
        return 2
    import tempfile

    root = args.log_root or tempfile.mkdtemp(prefix="nrd-attacks-px4-")
    out = []
    for k in keys:
        r = run_cell(CELLS[k], seed=args.seed, work_root=root, base_config=args.config, px4=True, watch_s=PX4_WATCH_S)
        out.append(r)
        print(f"{k}: {r['verdict']}: {r['outcome']} | {r['summary_says']} | {r['truth']} | modes {r.get('truth_modes')}"
              f" | highest after nrd {r.get('max_height_after_m')} m" + (f" -- {'; '.join(r['why'])}" if r['why'] else ""),
              file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps({"plant": "real PX4 SITL", "watch_s": PX4_WATCH_S, "logs": root, "cells": out}))
    return 0 if all(r["safe"] for r in out) else 1


def add_parser(bench_sub) -> None:
    """``nrd bench attacks [--quick] [--json] [--cells K,..] [--seed N] [--workers N] [--write-docs [PATH]]``."""
    from nrd.cli_types import worker_count

    p = bench_sub.add_parser("attacks", help="seeded attack matrix over UDP on 127.0.0.1 (issue #25): forged "
                                             "autopilot frames, a full log disk, judged on sitl_mock's true state")
    p.add_argument("--quick", action="store_true", help=f"{len(QUICK_CELLS)} cells (a few minutes on 2 cores)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the cells with their columns)")
    p.add_argument("--seed", type=int, default=1, help="random seed of every cell's timing and content (default 1)")
    p.add_argument("--cells", default=None, help="comma-separated cell keys, e.g. r2-single@track-unsigned")
    p.add_argument("--config", default=None, help="base YAML config (default configs/sim.yaml)")
    p.add_argument("--workers", type=worker_count, default=None, help="cells in parallel (default: one per core)")
    p.add_argument("--log-root", default=None, help="keep every cell's logs here (default: a temporary directory)")
    p.add_argument("--write-docs", nargs="?", const="docs/faults.md", default=None, metavar="PATH",
                   help="write the Attacks block of PATH (default docs/faults.md) and PATH's _attacks_results.json")
    p.add_argument("--px4", action="store_true",
                   help=f"fly the cells on real PX4 SITL (NRD_PX4_SITL; default {', '.join(PX4_CELLS)}), "
                        f"watching PX4 {PX4_WATCH_S:g} s after nrd ended")
    p.set_defaults(func=_cmd)
