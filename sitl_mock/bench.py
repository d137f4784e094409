"""``python -m sitl_mock.bench``: lockstep speed of sitl_mock with a minimal hover companion.

The companion is the recording's own (tests/data/px4_reference/README.md, "How the
recording was made"): 100 Hz SET_ATTITUDE_TARGET, type_mask 128, thrust =
hover + 0.2 (z - z_sp) + 0.16 v_z over cos(roll) cos(pitch), clamped 0.1..0.85,
z_sp ramping at 1 m/s to 2 m; rates p = -2 roll, q = -2 pitch; it streams 1 s,
switches to OFFBOARD, arms, climbs and hovers.  Both sides use the real MAVLink
codec through the in-memory link, so the figure includes encoding and parsing
every telemetry frame.  Reports the real-time factor (simulated s per wall s).
"""

from __future__ import annotations

import argparse
import json
import math
import time

from nrd.link.codec import MavCodec
from nrd.link.mavlink_ids import MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE, MAV_TYPE_GCS, MavCmd
from nrd.link.px4_modes import BASE_MODE_CUSTOM, MainMode
from sitl_mock.lockstep import Lockstep
from sitl_mock.sim import SitlMock

__all__ = ["hover_mission"]


def hover_mission(vehicle: str = "sih_quadx", hover_s: float = 30.0, scenario=None, seed: int = 0) -> dict:
    """Fly the recording's hover companion in lockstep; {sim_s, wall_s, rtf, z_final_m, frames}."""
    mock = SitlMock(vehicle, scenario, seed=seed)
    bench = Lockstep(mock)
    codec = MavCodec(255, 190)
    hover = mock.nominal_model.hover_throttle
    latest = {}
    t, dt = 0.0, 0.01
    t_stream, t_mode, t_arm = 5.0, 6.0, 6.2  # PX4 reaches STANDBY ~4.5 s after boot (rec. §1)
    t_end = t_arm + 4.0 + hover_s
    frames = 0
    wall0 = time.perf_counter()
    while t < t_end - 1e-9:
        t = round(t + dt, 9)
        bench.run_until(t)
        for _, data in bench.companion_receive(t):
            for msg in codec.feed(data):
                latest[msg.get_type()] = msg
                frames += 1
        lp, att = latest.get("LOCAL_POSITION_NED"), latest.get("ATTITUDE")
        if t >= t_stream:
            z, vz = (lp.z, lp.vz) if lp else (0.0, 0.0)
            roll, pitch = (att.roll, att.pitch) if att else (0.0, 0.0)
            z_sp = -min(2.0, max(0.0, t - t_arm))
            thrust = (hover + 0.2 * (z - z_sp) + 0.16 * vz) / max(math.cos(roll) * math.cos(pitch), 0.5)
            bench.companion_send(codec.pack("SET_ATTITUDE_TARGET", time_boot_ms=int(t * 1000), target_system=1,
                                            target_component=1, type_mask=128, q=[1.0, 0.0, 0.0, 0.0],
                                            body_roll_rate=-2.0 * roll, body_pitch_rate=-2.0 * pitch,
                                            body_yaw_rate=0.0, thrust=min(max(thrust, 0.1), 0.85)), t)
        if abs(t - 1.0 * round(t)) < 1e-9:
            bench.companion_send(codec.pack("HEARTBEAT", type=MAV_TYPE_GCS, autopilot=MAV_AUTOPILOT_INVALID,
                                            base_mode=0, custom_mode=0, system_status=MAV_STATE_ACTIVE,
                                            mavlink_version=3), t)
        for when, cmd, p1, p2 in ((t_mode, MavCmd.DO_SET_MODE, float(BASE_MODE_CUSTOM), float(MainMode.OFFBOARD)),
                                  (t_arm, MavCmd.COMPONENT_ARM_DISARM, 1.0, 0.0)):
            if abs(t - when) < 1e-9:
                bench.companion_send(codec.pack("COMMAND_LONG", target_system=1, target_component=1, command=cmd,
                                                confirmation=0, param1=p1, param2=p2, param3=0, param4=0, param5=0,
                                                param6=0, param7=0), t)
    wall = time.perf_counter() - wall0
    lp = latest.get("LOCAL_POSITION_NED")
    return {"vehicle": vehicle, "sim_s": round(t_end, 3), "hover_s": hover_s, "wall_s": round(wall, 3),
            "rtf": round(t_end / wall, 1), "z_final_m": round(lp.z, 3) if lp else None, "frames_received": frames,
            "armed": mock.armed}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sitl_mock.bench", description=__doc__.splitlines()[0])
    p.add_argument("--vehicle", default="sih_quadx")
    p.add_argument("--hover", type=float, default=30.0, help="hover duration, s")
    p.add_argument("--repeat", type=int, default=3, help="runs; the median is reported")
    args = p.parse_args(argv)
    runs = [hover_mission(args.vehicle, args.hover) for _ in range(max(1, args.repeat))]
    runs.sort(key=lambda r: r["rtf"])
    med = runs[len(runs) // 2]
    print(json.dumps({"median": med, "rtf_all": [r["rtf"] for r in runs]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
