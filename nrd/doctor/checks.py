"""The doctor's checks: pure functions, numbers in, :class:`CheckResult` out (no I/O, no clock).

Each check names the PX4 parameter (or MAVLink message) it reads, its rule, its pass / warn / fail
thresholds and the exact fix (the parameter value to set or the config key to change).  A parameter
the autopilot does not have (``None`` in ``params``) is a warn, "not present on this PX4", never a fail.

Sources: PX4_MAVLINK.md (the project's PX4 facts), PX4 main's parameter definitions (defaults as in
:mod:`sitl_mock.px4.params`), the MAVLink common.xml (sequence numbers, TIMESYNC).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Optional, Sequence

from nrd.core.frames import GRAVITY_MPS2

__all__ = ["CheckResult", "LinkReport", "VehicleSnapshot", "PARAMS", "SIH_PARAMS", "PASS", "WARN", "FAIL", "run_checks",
           "param_checks", "count_seq_gaps", "percentile", "worst_level", "failures", "sih_hover",
           "hte_bounds"]

PASS, WARN, FAIL = "pass", "warn", "fail"
_RANK = {PASS: 0, WARN: 1, FAIL: 2}

#: the parameters that say whether PX4's own simulator SIH flies the vehicle, and which: SYS_AUTOSTART (PX4's SITL
#: SIH airframes are 10040-10049, ROMFS init.d-posix/airframes), SYS_HITL (2: SIH on a flight controller),
#: SIH_VEHICLE_TYPE (0 quadcopter, 4 hexacopter), SIH_MASS (kg), SIH_T_MAX (N per rotor at full throttle)
SIH_PARAMS = ("SYS_AUTOSTART", "SYS_HITL", "SIH_VEHICLE_TYPE", "SIH_MASS", "SIH_T_MAX")
#: every PX4 parameter the checks read (the probe asks for each with PARAM_REQUEST_READ); names as in PX4 main
#: (2026-08: MPC_USE_HTE is gone, the hover thrust estimator always runs, bounded by HTE_THR_RANGE)
PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX",
          "MPC_THR_HOVER", "HTE_THR_RANGE", "MPC_TILTMAX_AIR", "EKF2_EV_CTRL", "EKF2_HGT_REF", "EKF2_EV_DELAY",
          "SER_TEL2_BAUD", "RC_MAP_OFFB_SW") + SIH_PARAMS

#: COM_OBL_RC_ACT values (PX4_MAVLINK.md "Entering OFFBOARD, arming, leaving")
OBL_ACTIONS = {0: "Position", 1: "Altitude", 2: "Manual", 3: "Return", 4: "Land", 5: "Hold", 6: "Terminate",
               7: "Disarm"}
#: MAV_AUTOPILOT_PX4
_PX4 = 12
#: the baud rate a 100 Hz pose stream needs at least (PX4's TELEM2 default; PX4_MAVLINK.md wire sizes)
FAST_BAUD = 921600


@dataclass(frozen=True)
class CheckResult:
    name: str
    level: str  # "pass" | "warn" | "fail"
    detail: str
    fix: str = ""


@dataclass(frozen=True)
class LinkReport:
    """What the probe measured on the link (counts over ``window_s`` after the stream requests settled)."""

    connect: str = ""
    serial_baud: Optional[int] = None  #: the configured baud of a serial connection; None: not serial
    requested_hz: Mapping[str, float] = field(default_factory=dict)  #: link.stream_rates_hz
    counts: Mapping[str, int] = field(default_factory=dict)  #: autopilot messages per name in the window
    window_s: float = 0.0
    refused: Mapping[str, str] = field(default_factory=dict)  #: SET_MESSAGE_INTERVAL refusals, name -> reason
    rtts_s: tuple = ()  #: TIMESYNC round trips (every matched reply)
    received: int = 0  #: autopilot frames counted by sequence number (every frame, decoded by nrd or not)
    lost: int = 0  #: frames missing from the sequence numbers
    undecoded: int = 0  #: of ``received``, the frames of message ids nrd's dialect lacks (no CRC to check)


@dataclass(frozen=True)
class VehicleSnapshot:
    """The autopilot as its messages showed it (HEARTBEAT, SYS_STATUS / BATTERY_STATUS, RC_CHANNELS)."""

    autopilot: Optional[int] = None
    type: Optional[int] = None
    target: Optional[tuple] = None
    mode: Optional[str] = None
    armed: Optional[bool] = None
    battery_pct: Optional[float] = None
    rc_present: bool = False


def _absent(name: str, param: str) -> CheckResult:
    return CheckResult(name, WARN, f"{param} not present on this PX4 (no PARAM_VALUE): check skipped",
                       f"read {param} in QGroundControl; a PX4 without it is older or newer than nrd knows")


def worst_level(results: Iterable[CheckResult]) -> str:
    return max((r.level for r in results), key=_RANK.__getitem__, default=PASS)


def failures(results: Iterable[CheckResult]) -> list:
    return [r for r in results if r.level == FAIL]


# --------------------------------------------------------------------------- offboard loss


def offboard_loss_timeout(com_of_loss_t: Optional[float], guard_gap_s: float, rate_radps: float) -> CheckResult:
    """COM_OF_LOSS_T (s): how long PX4 holds the last setpoint before its offboard-loss failsafe.

    Rule: above nrd's own gap guard (``guard.max_command_gap_s``, 0.25 s: nrd lands first), and short,
    since a dead nrd leaves its last body-rate + thrust setpoint held that long.  fail: <= the guard's gap
    (PX4 fails safe on a gap nrd tolerates; 0 included: current PX4 counts any gap as a loss, older PX4,
    whose default was 0, acted at once after its own loss detection) or > 1.0 s (PX4's default is the
    longest accepted); warn: > 0.5 s; pass: (gap, 0.5].  Fix: COM_OF_LOSS_T 0.5.
    """
    name = "offboard-loss-timeout"
    if com_of_loss_t is None:
        return _absent(name, "COM_OF_LOSS_T")
    t = float(com_of_loss_t)
    good = min(1.0, max(0.5, 2.0 * guard_gap_s))
    fix = f"set COM_OF_LOSS_T {good:g}"
    turn = math.degrees(rate_radps * t)
    if t <= guard_gap_s:
        return CheckResult(name, FAIL, f"COM_OF_LOSS_T is {t:g} s, not above nrd's guard.max_command_gap_s "
                                       f"{guard_gap_s:g} s: PX4's failsafe would fire on a setpoint gap nrd's "
                                       "guard still tolerates", fix)
    held = (f"if nrd stops, PX4 holds its last rate setpoint {t:g} s (up to {turn:.0f} deg of rotation at "
            f"nrd's {rate_radps:g} rad/s barrier) before COM_OBL_RC_ACT")
    if t > 1.0:
        return CheckResult(name, FAIL, f"COM_OF_LOSS_T is {t:g} s, above PX4's 1.0 s default: {held}", fix)
    if t > 0.5:
        return CheckResult(name, WARN, f"COM_OF_LOSS_T is {t:g} s: {held}", fix)
    return CheckResult(name, PASS, f"COM_OF_LOSS_T {t:g} s: above nrd's {guard_gap_s:g} s gap guard, at most "
                                   f"{turn:.0f} deg of held rotation")


def offboard_loss_action(com_obl_rc_act: Optional[float]) -> CheckResult:
    """COM_OBL_RC_ACT: PX4's action on offboard loss (0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land,
    5 Hold, 6 Terminate, 7 Disarm; PX4_MAVLINK.md, PX4 commander).

    Rule: after nrd is gone nobody flies the vehicle, so the action must bring it down.  pass: 4 Land;
    warn: 3 Return (climbs to RTL_RETURN_ALT first: indoors that is the ceiling), 0 Position / 1 Altitude
    (PX4's default 0: a pilot on the sticks takes over; without RC PX4 falls back on its own, recorded on
    SITL: Return); fail: 5 Hold (hovers with nobody in control until the battery failsafe), 2 Manual
    (throttle straight from the sticks: no pilot, no hover), 6 Terminate / 7 Disarm (motors off in the
    air), any other value.  Fix: COM_OBL_RC_ACT 4.
    """
    name = "offboard-loss-action"
    if com_obl_rc_act is None:
        return _absent(name, "COM_OBL_RC_ACT")
    a = int(com_obl_rc_act)
    label = f"COM_OBL_RC_ACT is {a} ({OBL_ACTIONS.get(a, 'not a PX4 action')})"
    fix = "set COM_OBL_RC_ACT 4 (Land)"
    if a == 4:
        return CheckResult(name, PASS, f"{label}: PX4 lands if nrd's setpoints stop")
    if a == 3:
        return CheckResult(name, WARN, f"{label}: PX4 climbs to RTL_RETURN_ALT before it lands (indoors: the "
                                       "ceiling)", fix)
    if a in (0, 1):
        return CheckResult(name, WARN, f"{label}: a pilot-flown mode, it relies on an RC pilot taking over (without "
                                       "RC PX4 picks a fallback of its own)", fix)
    why = {5: "the vehicle keeps hovering with nobody in control until the battery runs out",
           2: "throttle comes straight from the sticks: with no pilot there the vehicle drops or climbs",
           6: "the motors stop in the air", 7: "the motors stop in the air"}.get(a, "PX4 does not define it")
    return CheckResult(name, FAIL, f"{label}: {why}", fix)


# --------------------------------------------------------------------------- limits


def rate_limits(px4_deg_s: Sequence[Optional[float]], barrier_radps: Sequence[float]) -> CheckResult:
    """MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX (deg/s) against nrd's rate barrier per axis
    (``controller.rate_limit_radps``, and nr_plus's on top of it).

    PX4 does not apply these limits to offboard body-rate setpoints (PX4_MAVLINK.md), but its own
    attitude loop does: every hand-back (hold, land, RC) and ``--controller px4`` / ``px4-ff`` turn at
    most this fast.  Rule: fail if any PX4 limit is below nrd's barrier on that axis (PX4 flies the
    vehicle slower than nrd's own box assumes); pass otherwise.  Fix: the PX4 limit, or a smaller barrier.
    """
    name = "rate-limits"
    names = ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")
    missing = [n for n, v in zip(names, px4_deg_s) if v is None]
    if len(missing) == len(names):
        return _absent(name, "/".join(names))
    low, fixes = [], []
    for i, (n, v) in enumerate(zip(names, px4_deg_s)):
        need = math.degrees(barrier_radps[i])
        if v is not None and float(v) < need - 1e-6:
            low.append(f"{n} {float(v):g} deg/s < {need:.1f} deg/s")
            fixes.append(f"set {n} >= {math.ceil(need)} (or controller.rate_limit_radps[{i}] <= "
                         f"{math.radians(float(v)):.3f})")
    if low:
        return CheckResult(name, FAIL, "below nrd's rate barrier: " + ", ".join(low) + " (PX4's own modes and "
                                       "px4-ff turn slower than nrd's box)", "; ".join(fixes))
    shown = "/".join("?" if v is None else f"{float(v):g}" for v in px4_deg_s)
    barrier = "/".join(f"{math.degrees(b):.1f}" for b in barrier_radps)
    detail = f"{shown} deg/s >= nrd's barrier {barrier} deg/s"
    if missing:
        return CheckResult(name, WARN, detail + f"; {', '.join(missing)} not present on this PX4",
                           "read the missing limits in QGroundControl")
    return CheckResult(name, PASS, detail)


#: PX4's SITL SIH airframes (ROMFS init.d-posix/airframes: 10040 sihsim_quadx ... 10045 sihsim_rover_ackermann)
SIH_SITL_AIRFRAMES = range(10040, 10050)
#: SIH_VEHICLE_TYPE -> (rotors, thrust exponent): simulator_sih's generate_force_and_torques, quadcopter
#: T = SIH_T_MAX * sum(u_i), hexacopter T = SIH_T_MAX * sum(u_i |u_i|)
_SIH_ROTORS = {0: (4, 1.0), 4: (6, 2.0)}


def sih_hover(params: Mapping[str, Optional[float]]) -> Optional[tuple]:
    """(hover throttle, SIH_MASS, how) when PX4's own simulator SIH flies the vehicle, else None.

    SIH flies it when SYS_HITL is 2 (SIH on a flight controller) or SYS_AUTOSTART is one of PX4's SITL SIH airframes
    (:data:`SIH_SITL_AIRFRAMES`), with a multicopter SIH_VEHICLE_TYPE.  Hover: every rotor at the same u,
    n SIH_T_MAX u^k = SIH_MASS g (n, k of :data:`_SIH_ROTORS`; g standard gravity, SIH's WGS-84 gravity at its
    latitude differs by < 0.1 %)."""
    g = params.get
    autostart, hitl, kind, mass, t_max = (g(n) for n in SIH_PARAMS)
    if mass is None or t_max is None or not float(t_max) > 0 or not float(mass) > 0:
        return None
    if not ((hitl is not None and int(hitl) == 2) or (autostart is not None and int(autostart) in SIH_SITL_AIRFRAMES)):
        return None
    rotors = _SIH_ROTORS.get(int(kind) if kind is not None else 0)
    if rotors is None:
        return None
    n, k = rotors
    u = (float(mass) * GRAVITY_MPS2 / (n * float(t_max))) ** (1.0 / k)
    how = f"SIH flies SIH_MASS {float(mass):g} kg on {n} x SIH_T_MAX {float(t_max):g} N"
    return u, float(mass), how


def hte_bounds(mpc_thr_hover: float, hte_thr_range: float) -> tuple:
    """The interval PX4's hover thrust estimator keeps its estimate in (mc_hover_thrust_estimator updateParams):
    [MPC_THR_HOVER - HTE_THR_RANGE clamped to 0..0.8, MPC_THR_HOVER + HTE_THR_RANGE clamped to 0.2..0.9]."""
    h, r = float(mpc_thr_hover), float(hte_thr_range)
    return min(max(h - r, 0.0), 0.8), min(max(h + r, 0.2), 0.9)


def _graded(name: str, size: float, warn_above: float, fail_above: float, detail: str, fix: str, fail_note: str,
            warn_note: str) -> CheckResult:
    if size > fail_above:
        return CheckResult(name, FAIL, detail + fail_note, fix)
    if size > warn_above:
        return CheckResult(name, WARN, detail + warn_note, fix)
    return CheckResult(name, PASS, detail)


def hover_throttle(mpc_thr_hover: Optional[float], model_hover: float, mass_kg: float,
                   hte_thr_range: Optional[float] = None, sih: Optional[tuple] = None,
                   force_at=None) -> CheckResult:
    """The hover throttle: what nrd's thrust model needs to hover ``vehicle.mass_kg`` (``model_hover``,
    ThrustModel.hover_throttle) against what the vehicle needs, where PX4 says it.

    PX4 estimates its hover thrust in flight only (mc_hover_thrust_estimator: armed and in the air, reset to
    MPC_THR_HOVER on disarm) and sends no MAVLink message of it, so a doctor on the ground compares with:

    * **SIH flies the vehicle** (:func:`sih_hover`): the simulator's own hover throttle, from SIH_MASS and SIH_T_MAX,
      the vehicle's truth.  Rule on e = F(u_sih) / (vehicle.mass_kg g) - 1, nrd's thrust model F (``force_at``) at
      that throttle against the weight nrd assumes (the mass error, for a right thrust curve): pass |e| <= 5 %,
      warn <= 20 %, fail beyond.  MPC_THR_HOVER is not the vehicle's hover throttle here (SIH_MASS does not change
      it; PX4's estimator learns the difference in flight); it fails only when SIH's hover throttle lies outside
      :func:`hte_bounds`, beyond what that estimator can reach.
    * **otherwise, MPC_THR_HOVER**, PX4's starting value for its estimate, which stays within
      :func:`hte_bounds` (MPC_THR_HOVER +- HTE_THR_RANGE).  fail: nrd's value outside those bounds (PX4's estimate
      cannot reach it: its own modes -- every hand-back, its land detector -- fly a wrong hover thrust); warn: more
      than 0.15 from MPC_THR_HOVER (PX4 starts that far off after a hand-back); pass otherwise, saying that this
      does not check vehicle.mass_kg (``nrd identify`` measures the hover throttle).  Without HTE_THR_RANGE (a PX4
      without the estimator) MPC_THR_HOVER is PX4's hover thrust: warn beyond 0.05, fail beyond 0.15.
    """
    name = "hover-throttle"
    model = f"nrd's thrust model hovers vehicle.mass_kg {mass_kg:g} kg at throttle {model_hover:.3f}"
    if sih is not None:
        u, sih_mass, how = sih
        f_model = force_at(u) if force_at is not None else None
        if f_model is None or not f_model > 0:
            e = u / model_hover - 1.0  # a thrust linear in u
        else:
            e = f_model / (mass_kg * GRAVITY_MPS2) - 1.0
        detail = (f"{how}: it hovers at throttle {u:.3f}; {model} ({100 * e:+.1f} % thrust at SIH's hover throttle"
                  f"{'' if f_model is None else f': {f_model:.2f} N, the weight of {f_model / GRAVITY_MPS2:.3g} kg'})")
        fix = (f"set vehicle.mass_kg and controller.mass_kg {sih_mass:g} (SIH_MASS), and a thrust model of "
               f"SIH_T_MAX per rotor, or run nrd identify")
        if mpc_thr_hover is not None and hte_thr_range is not None:
            lo, hi = hte_bounds(mpc_thr_hover, hte_thr_range)
            if not lo <= u <= hi:
                return CheckResult(name, FAIL, detail + f"; PX4's hover thrust estimate stays within [{lo:.2f}, "
                                                        f"{hi:.2f}] (MPC_THR_HOVER +- HTE_THR_RANGE): it cannot "
                                                        "reach SIH's (PX4's own modes fly a wrong hover thrust)",
                                   f"set MPC_THR_HOVER {u:.2f}")
        return _graded(name, abs(e), 0.05, 0.20, detail, fix, ": beyond 20 %", ": beyond 5 %")
    if mpc_thr_hover is None:
        return _absent(name, "MPC_THR_HOVER")
    h = float(mpc_thr_hover)
    d = h - model_hover
    fix = (f"set MPC_THR_HOVER {model_hover:.2f}; if PX4's value is right, check vehicle.mass_kg and "
           "vehicle.thrust_model (nrd identify measures the hover throttle)")
    if hte_thr_range is None:
        detail = (f"MPC_THR_HOVER {h:g} (no HTE_THR_RANGE: no hover thrust estimator, PX4 hovers on this value); "
                  f"{model} ({d:+.3f})")
        return _graded(name, abs(d), 0.05, 0.15, detail, fix, ": beyond 0.15, PX4's own modes sag or jump at "
                                                              "hand-back", ": beyond 0.05")
    lo, hi = hte_bounds(h, hte_thr_range)
    detail = (f"MPC_THR_HOVER {h:g}, where PX4's hover thrust estimator starts; in flight it learns within "
              f"[{lo:.2f}, {hi:.2f}] (+- HTE_THR_RANGE {float(hte_thr_range):g}); {model} ({d:+.3f})")
    if not lo <= model_hover <= hi:
        return CheckResult(name, FAIL, detail + ": outside, PX4's estimate cannot reach it (its own modes, every "
                                                "hand-back and its land detector, fly a wrong hover thrust)", fix)
    if abs(d) > 0.15:
        return CheckResult(name, WARN, detail + ": beyond 0.15, PX4 starts that far off after a hand-back", fix)
    return CheckResult(name, PASS, detail + ": inside. PX4 sends no hover thrust estimate over MAVLink, so this does "
                                            "not check vehicle.mass_kg (nrd identify measures the hover throttle)")


def tilt_limit(mpc_tiltmax_air: Optional[float], max_tilt_deg: float) -> CheckResult:
    """MPC_TILTMAX_AIR (deg) against ``vehicle.max_tilt_deg``, the tilt the trajectory check allows.

    Rule: fail if PX4's limit is smaller (a trajectory nrd accepts tilts beyond what PX4's own
    position controller, px4-ff and every hand-back, flies); pass otherwise.
    """
    name = "tilt-limit"
    if mpc_tiltmax_air is None:
        return _absent(name, "MPC_TILTMAX_AIR")
    p = float(mpc_tiltmax_air)
    if p < max_tilt_deg - 1e-6:
        return CheckResult(name, FAIL, f"MPC_TILTMAX_AIR {p:g} deg is below vehicle.max_tilt_deg {max_tilt_deg:g} "
                                       "deg: nrd accepts trajectories PX4's own controller cannot fly",
                           f"set vehicle.max_tilt_deg {p:g} in the config, or MPC_TILTMAX_AIR {max_tilt_deg:g}")
    return CheckResult(name, PASS, f"MPC_TILTMAX_AIR {p:g} deg >= vehicle.max_tilt_deg {max_tilt_deg:g} deg")


# --------------------------------------------------------------------------- EKF2 vision


def ekf2_vision(params: Mapping[str, Optional[float]], *, mocap: bool, relay: bool, timesync_answered: bool,
                one_way_ms: Optional[float] = None) -> list:
    """EKF2_EV_CTRL / EKF2_HGT_REF / EKF2_EV_DELAY when nrd relays motion capture to PX4 (``pose.mocap`` and
    ``pose.relay``; rules and wording: :func:`nrd.pose.relay.ekf2_advice`).

    EKF2_EV_CTRL without bits 0 and 1 -> fail (the relayed position is ignored); EKF2_HGT_REF not 3 ->
    warn; EKF2_EV_DELAY -> warn when nrd does not answer PX4's TIMESYNC (stamps then mean arrival time) and
    it is 0 or more than 5 ms from the measured one-way latency.  No mocap or no relay: pass "not used".
    """
    from nrd.pose.relay import ekf2_advice

    if not mocap or not relay:
        why = "pose.source px4" if not mocap else "pose.relay false: PX4 gets no vision"
        return [CheckResult("ekf2-vision", PASS, f"not used ({why})")]
    out = []
    ctrl = params.get("EKF2_EV_CTRL")
    if ctrl is None:
        out.append(_absent("ekf2-ev-ctrl", "EKF2_EV_CTRL"))
    else:
        msg = ekf2_advice({"EKF2_EV_CTRL": ctrl}, timesync_answered=True, capture_to_arrival_ms=None)
        out.append(CheckResult("ekf2-ev-ctrl", FAIL, msg[0], "set EKF2_EV_CTRL 15 (at least 3)") if msg else
                   CheckResult("ekf2-ev-ctrl", PASS, f"EKF2_EV_CTRL {int(ctrl)}: vision position fused"))
    hgt = params.get("EKF2_HGT_REF")
    if hgt is None:
        out.append(_absent("ekf2-hgt-ref", "EKF2_HGT_REF"))
    else:
        msg = ekf2_advice({"EKF2_HGT_REF": hgt}, timesync_answered=True, capture_to_arrival_ms=None)
        out.append(CheckResult("ekf2-hgt-ref", WARN, msg[0], "set EKF2_HGT_REF 3") if msg else
                   CheckResult("ekf2-hgt-ref", PASS, "EKF2_HGT_REF 3: height from vision"))
    delay = params.get("EKF2_EV_DELAY")
    if delay is None:
        out.append(_absent("ekf2-ev-delay", "EKF2_EV_DELAY"))
    elif timesync_answered:
        out.append(CheckResult("ekf2-ev-delay", PASS, f"EKF2_EV_DELAY {float(delay):g} ms: nrd answers PX4's "
                                                      "TIMESYNC, the relay's stamps carry the capture time"))
    else:
        latency = one_way_ms
        msg = ekf2_advice({"EKF2_EV_DELAY": delay}, timesync_answered=False, capture_to_arrival_ms=latency)
        if not msg and float(delay) == 0.0:
            msg = ["EKF2_EV_DELAY is 0 ms but nrd does not answer PX4's TIMESYNC: EKF2 takes late vision as current"]
        good = f"{latency:.0f}" if latency is not None else "the capture-to-arrival latency in ms"
        out.append(CheckResult("ekf2-ev-delay", WARN, msg[0], f"set EKF2_EV_DELAY {good}") if msg else
                   CheckResult("ekf2-ev-delay", PASS, f"EKF2_EV_DELAY {float(delay):g} ms"))
    return out


# --------------------------------------------------------------------------- link, RC, battery


def serial_baud(baud: Optional[int], ser_tel2_baud: Optional[float], pose_rate_hz: float) -> CheckResult:
    """The serial connection's baud against SER_TEL2_BAUD (TELEM2, the companion port on Pixhawk boards; PX4 default
    921600) and the pose rate.

    Rule: UDP -> pass "not serial".  A serial link the doctor heard a HEARTBEAT on decodes at nrd's baud, so the
    two ends agree whatever PX4's parameter says (a wrong baud gives no frames: the doctor stops before its checks,
    "no autopilot HEARTBEAT"): SER_TEL2_BAUD absent -> pass (PX4 runs MAVLink on the device itself, as SITL's
    ``--serial``); another baud -> warn (nrd is on another port than TELEM2, whose SER_*_BAUD is the one that
    counts).  Below 921600 with a pose stream of >= 100 Hz -> warn (ODOMETRY at 100 Hz plus the rest does not fit:
    PX4_MAVLINK.md "Serial stream rates").
    """
    name = "serial-baud"
    if baud is None:
        return CheckResult(name, PASS, "not serial (UDP)")
    if baud < FAST_BAUD and pose_rate_hz >= 100.0:
        return CheckResult(name, WARN, f"{baud} baud for a {pose_rate_hz:g} Hz pose stream: below {FAST_BAUD}, "
                                       "the streams will not all fit",
                           f"set SER_TEL2_BAUD {FAST_BAUD} and connect at :{FAST_BAUD}")
    if ser_tel2_baud is None:
        return CheckResult(name, PASS, f"frames decode at nrd's {baud} baud; PX4 has no SER_TEL2_BAUD (MAVLink started "
                                       "on the device itself, as PX4 SITL's --serial)")
    px4 = int(ser_tel2_baud)
    if px4 != int(baud):
        return CheckResult(name, WARN, f"frames decode at nrd's {baud} baud, but PX4's TELEM2 runs at {px4} "
                                       "(SER_TEL2_BAUD): nrd is on another port than TELEM2",
                           "check the SER_*_BAUD of the port nrd is wired to (MAV_x_CONFIG names it)")
    return CheckResult(name, PASS, f"{baud} baud on both ends")


def rc_offboard_switch(rc_map_offb_sw: Optional[float], rc_present: bool, channel: int,
                       rc_required: bool) -> CheckResult:
    """RC_MAP_OFFB_SW (PX4 default 0: unassigned) against ``guard.rc_offboard_channel``.

    Rule: RC present (RC_CHANNELS received): mapped to the same channel -> pass, to another -> fail (the
    pilot's switch and nrd's hand-back disagree), unmapped -> warn (only nrd watches the switch: PX4 stays in
    OFFBOARD until the offboard-loss failsafe).  No RC: fail if ``guard.rc_required``, else pass.
    """
    name = "rc-offboard-switch"
    if not rc_present:
        if rc_required:
            return CheckResult(name, FAIL, "guard.rc_required is true but PX4 sends no RC_CHANNELS",
                               "connect and bind the RC receiver, or set guard.rc_required false")
        return CheckResult(name, PASS, "no RC: nrd does not rely on it (guard.rc_required false)")
    if rc_map_offb_sw is None:
        return _absent(name, "RC_MAP_OFFB_SW")
    m = int(rc_map_offb_sw)
    if m == channel:
        return CheckResult(name, PASS, f"RC_MAP_OFFB_SW {m} = guard.rc_offboard_channel")
    if m == 0:
        return CheckResult(name, WARN, f"RC_MAP_OFFB_SW is 0 (unassigned): only nrd's guard watches channel "
                                       f"{channel}; PX4 does not leave OFFBOARD on the switch",
                           f"set RC_MAP_OFFB_SW {channel}")
    return CheckResult(name, FAIL, f"RC_MAP_OFFB_SW is {m} but guard.rc_offboard_channel is {channel}: the switch "
                                   "PX4 reads is not the one nrd hands back on",
                       f"set RC_MAP_OFFB_SW {channel}, or guard.rc_offboard_channel {m}")


def battery(remaining_pct: Optional[float], battery_low_pct: float) -> CheckResult:
    """SYS_STATUS / BATTERY_STATUS battery_remaining (%) before a flight.

    Rule: unknown -> warn; below ``guard.battery_low_pct`` + 10 -> fail (the guard would return and land
    within the mission); below 50 -> warn; else pass.  Fix: charge or swap the battery.
    """
    name = "battery"
    if remaining_pct is None:
        return CheckResult(name, WARN, "remaining charge unknown (no battery_remaining in SYS_STATUS / "
                                       "BATTERY_STATUS)", "check PX4's battery setup (BAT1_* parameters)")
    p = float(remaining_pct)
    floor = battery_low_pct + 10.0
    if p < floor:
        return CheckResult(name, FAIL, f"{p:.0f} % remaining, below guard.battery_low_pct + 10 = {floor:g} %",
                           "charge or swap the battery")
    if p < 50.0:
        return CheckResult(name, WARN, f"{p:.0f} % remaining, below 50 %", "charge or swap the battery")
    return CheckResult(name, PASS, f"{p:.0f} % remaining")


def _achieved_hz(count: int, window_s: float) -> float:
    return count / window_s if window_s > 0 else 0.0


def _short(count: int, window_s: float, requested_hz: float) -> bool:
    """Below 80 % of the requested rate, with one message of slack for the window's edges."""
    return (count + 1) / window_s < 0.8 * requested_hz if window_s > 0 else True


def pose_stream(name: Optional[str], requested_hz: float, count: int, window_s: float,
                min_pose_rate_hz: float) -> CheckResult:
    """The pose stream (ODOMETRY, else LOCAL_POSITION_NED) after SET_MESSAGE_INTERVAL: fail below
    ``guard.min_pose_rate_hz`` (the guard would hold and land), warn below 80 % of ``link.stream_rates_hz``."""
    check = "pose-stream"
    hz = _achieved_hz(count, window_s)
    label = f"{name} at {hz:.1f} Hz (requested {requested_hz:g} Hz)"
    if hz < min_pose_rate_hz:
        return CheckResult(check, FAIL, f"{label}: below guard.min_pose_rate_hz {min_pose_rate_hz:g} Hz",
                           "check MAV_x_RATE / the link's data rate (serial: SER_TEL2_BAUD 921600) and the "
                           "stream refusals")
    if _short(count, window_s, requested_hz):
        return CheckResult(check, WARN, f"{label}: below 80 % of the request",
                           "check MAV_x_RATE and the link's data rate")
    return CheckResult(check, PASS, label)


def stream_rates(requested: Mapping[str, float], counts: Mapping[str, int], window_s: float,
                 refused: Mapping[str, str], skip: Iterable[str] = ()) -> CheckResult:
    """Every other requested stream (``link.stream_rates_hz`` > 0): warn if refused or below 80 % of its rate."""
    skip = set(skip)
    short = [f"{n} {_achieved_hz(counts.get(n, 0), window_s):.1f}/{hz:g} Hz" for n, hz in requested.items()
             if hz > 0 and n not in skip and n not in refused and _short(counts.get(n, 0), window_s, hz)]
    bad = short + [f"{n} refused ({why})" for n, why in refused.items() if n not in skip]
    if bad:
        return CheckResult("stream-rates", WARN, "below 80 % of link.stream_rates_hz: " + "; ".join(bad),
                           "check MAV_x_RATE and the link's data rate, or drop the stream from link.stream_rates_hz")
    n = sum(1 for n, hz in requested.items() if hz > 0 and n not in skip)
    return CheckResult("stream-rates", PASS, f"{n} requested streams at >= 80 % of their rates")


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) with linear interpolation between order statistics."""
    xs = sorted(float(v) for v in values)
    if not xs:
        raise ValueError("percentile of no values")
    k = (len(xs) - 1) * q / 100.0
    lo = math.floor(k)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def timesync(rtts_s: Sequence[float]) -> CheckResult:
    """TIMESYNC (111) round trips: median and jitter (p95 - p5).  warn: median > 20 ms or jitter > 10 ms;
    fail: either > 100 ms; no reply -> warn (PX4 answers TIMESYNC on every MAVLink instance)."""
    name = "timesync"
    if not rtts_s:
        return CheckResult(name, WARN, "no TIMESYNC reply", "check link.timesync_hz > 0 and the uplink")
    med, jit = percentile(rtts_s, 50), percentile(rtts_s, 95) - percentile(rtts_s, 5)
    detail = f"round trip median {med * 1e3:.1f} ms, jitter (p95 - p5) {jit * 1e3:.1f} ms over {len(rtts_s)}"
    fix = "use a wired link (serial or Ethernet) and keep the companion's CPU free"
    if med > 0.1 or jit > 0.1:
        return CheckResult(name, FAIL, detail + ": above 100 ms", fix)
    if med > 0.02 or jit > 0.01:
        return CheckResult(name, WARN, detail + ": above 20 ms / 10 ms", fix)
    return CheckResult(name, PASS, detail)


def count_seq_gaps(seqs: Iterable[int]) -> tuple:
    """(received, lost) from one sender's MAVLink sequence numbers (uint8, +1 per frame sent), every frame
    verified: :func:`nrd.doctor.seqcount.count_frames`'s rule (d = (seq - last) mod 256: 1 in order, 2..128
    d - 1 frames lost, 0 a duplicate, above 128 a late frame, one of those counted lost arriving after all)."""
    from nrd.doctor.seqcount import count_frames

    return count_frames((0, s, True) for s in seqs)


def message_loss(received: int, lost: int, undecoded: int = 0) -> CheckResult:
    """Loss of the autopilot's frames from its MAVLink sequence numbers, every frame counted whether nrd decodes
    its message id or not (:mod:`nrd.doctor.seqcount`): warn > 1 %, fail > 10 %."""
    name = "message-loss"
    total = received + lost
    if total == 0:
        return CheckResult(name, WARN, "no autopilot frames counted", "check the link")
    frac = lost / total
    detail = (f"{lost} of {total} autopilot frames lost ({100 * frac:.1f} %; {undecoded} of those received are of "
              "message ids nrd does not decode, counted by their sequence numbers too)")
    fix = "check the cable / radio and the link's data rate (MAV_x_RATE, baud)"
    if frac > 0.10:
        return CheckResult(name, FAIL, detail + ": above 10 %", fix)
    if frac > 0.01:
        return CheckResult(name, WARN, detail + ": above 1 %", fix)
    return CheckResult(name, PASS, detail)


def autopilot(vehicle: VehicleSnapshot) -> CheckResult:
    """HEARTBEAT: a PX4 (MAV_AUTOPILOT_PX4 12), disarmed; anything else -> warn (the doctor only reads)."""
    v = vehicle
    who = f"autopilot {v.autopilot} type {v.type} at {v.target}, mode {v.mode}, {'armed' if v.armed else 'disarmed'}"
    if v.autopilot != _PX4:
        return CheckResult("autopilot", WARN, f"{who}: not PX4, the parameter checks assume PX4's names",
                           "connect to the PX4 autopilot")
    if v.armed:
        return CheckResult("autopilot", WARN, f"{who}: armed (nrd flies only a vehicle it arms itself)",
                           "land and disarm first")
    return CheckResult("autopilot", PASS, who)


# --------------------------------------------------------------------------- all together


def _barrier(cfg: Any) -> tuple:
    """Per axis the largest body rate nrd's controllers command: ``controller`` and nr_plus applied to it."""
    ctl = tuple(cfg.controller.rate_limit_radps)
    try:
        plus = tuple(cfg.nr_plus.apply(cfg.controller).rate_limit_radps)
    except (AttributeError, ValueError):
        plus = ctl
    return tuple(max(a, b) for a, b in zip(ctl, plus))


def param_checks(params: Mapping[str, Optional[float]], cfg: Any, vehicle: VehicleSnapshot,
                 one_way_ms: Optional[float] = None) -> list:
    """The checks of PX4's parameters and the vehicle's state (no link measurement): what a mission's
    preflight runs.  ``params``: PX4 name -> value, None (or missing) when PX4 does not have it."""
    g = params.get
    barrier = _barrier(cfg)
    model = cfg.vehicle.build_thrust_model()
    model_hover = model.hover_throttle(cfg.vehicle.mass_kg)
    out = [offboard_loss_timeout(g("COM_OF_LOSS_T"), cfg.guard.max_command_gap_s, max(barrier)),
           offboard_loss_action(g("COM_OBL_RC_ACT")),
           rate_limits((g("MC_ROLLRATE_MAX"), g("MC_PITCHRATE_MAX"), g("MC_YAWRATE_MAX")), barrier),
           hover_throttle(g("MPC_THR_HOVER"), model_hover, cfg.vehicle.mass_kg, g("HTE_THR_RANGE"), sih_hover(params),
                          model.force_from_throttle),
           tilt_limit(g("MPC_TILTMAX_AIR"), cfg.vehicle.max_tilt_deg)]
    mocap = bool(getattr(cfg.pose, "mocap", False))
    out += ekf2_vision(params, mocap=mocap, relay=bool(cfg.pose.relay), timesync_answered=mocap and cfg.pose.relay,
                       one_way_ms=one_way_ms)
    out.append(rc_offboard_switch(g("RC_MAP_OFFB_SW"), vehicle.rc_present, cfg.guard.rc_offboard_channel,
                                  cfg.guard.rc_required))
    out.append(battery(vehicle.battery_pct, cfg.guard.battery_low_pct))
    return out


def pose_sources(availability: Mapping[str, Optional[str]], configured: str) -> CheckResult:
    """Which pose sources this install can use (their client library importable; ``nrd.pose.POSE_LIBRARIES``).

    fail: the configured ``pose.source`` cannot be used here; pass otherwise (the others named either way)."""
    usable = [n for n, why in availability.items() if why is None]
    missing = {n: why for n, why in availability.items() if why is not None}
    detail = f"usable here: {', '.join(usable) or 'none'}"
    if missing:
        detail += "; not installed: " + "; ".join(f"{n} ({why})" for n, why in missing.items())
    if configured in missing:
        return CheckResult("pose_sources", "fail", f"pose.source {configured} cannot fly on this install; {detail}",
                           fix=f"install its client library ({missing[configured].split(': ', 1)[-1]}) or set "
                               f"pose.source to one of {', '.join(usable)}")
    return CheckResult("pose_sources", "pass", f"pose.source {configured}; {detail}")


def compiled_kernels(backend: Mapping[str, Any], controller: str, predictor: str) -> CheckResult:
    """Which code the controller's predictor runs (:func:`nrd.control.compiled.backend`, issue #27).

    pass: numba's kernels (or the controller does not use the nonlinear predictor); warn: ``controller`` flies the
    nonlinear predictor on the plain-Python reference path, several times slower per tick (``nrd bench controller``)."""
    name, reason = backend.get("name"), backend.get("reason", "")
    if name == "numba":
        return CheckResult("compiled_kernels", "pass", f"nonlinear predictor compiled: {reason} "
                                                       f"(loaded in {float(backend.get('load_s', 0.0)):.2f} s)")
    if predictor != "nonlinear":
        return CheckResult("compiled_kernels", "pass", f"{controller} uses the {predictor} predictor (numpy); "
                                                       f"the compiled path is not needed ({reason})")
    return CheckResult("compiled_kernels", "warn",
                       f"{controller} runs the nonlinear predictor on the plain-Python path: {reason}",
                       fix="install numba where it has wheels (x86_64, aarch64: pip install numba) and unset "
                           "NRD_COMPILED; `nrd bench controller` shows the cost per step")


def run_checks(params: Mapping[str, Optional[float]], cfg: Any, link: LinkReport,
               vehicle: VehicleSnapshot) -> list:
    """Every check, in a fixed order: the autopilot, its parameters, RC, battery, then the link."""
    one_way = 0.5e3 * percentile(link.rtts_s, 50) if link.rtts_s else None
    out = [autopilot(vehicle)] + param_checks(params, cfg, vehicle, one_way)
    out.insert(-2, serial_baud(link.serial_baud, params.get("SER_TEL2_BAUD"), cfg.link.pose_rate_hz()))
    req = {n: float(hz) for n, hz in link.requested_hz.items()}
    pose = "ODOMETRY" if req.get("ODOMETRY", 0) > 0 else ("LOCAL_POSITION_NED" if req.get("LOCAL_POSITION_NED", 0) > 0
                                                          else None)
    if pose is not None:
        out.append(pose_stream(pose, req[pose], link.counts.get(pose, 0), link.window_s, cfg.guard.min_pose_rate_hz))
    skip = {pose} | (set() if vehicle.rc_present else {"RC_CHANNELS"})  # PX4 sends RC_CHANNELS only with RC
    out.append(stream_rates(req, link.counts, link.window_s, link.refused, skip=skip - {None}))
    out.append(timesync(link.rtts_s))
    out.append(message_loss(link.received, link.lost, link.undecoded))
    return out
