"""Field values of the telemetry PX4 streams on the companion link (pure builders).

Each builder returns ``(message_name, fields)`` for :meth:`nrd.link.codec.MavCodec.pack`;
values follow common.xml and PX4's mavlink streams (PX4_MAVLINK.md "Telemetry"):
LOCAL_POSITION_NED in NED; ODOMETRY frame_id and child_frame_id LOCAL_NED (1) as recorded,
NED velocity (PX4 >= 1.14), quaternion body FRD -> NED, body rates FRD,
estimator_type 8 (AUTOPILOT) and quality 0 as recorded; HEARTBEAT type 2 (quadrotor),
autopilot 12 (PX4), mavlink_version 3; STATUSTEXT chunked into 50-character
pieces sharing an ``id`` (rec. §3).  ``e`` is a :class:`sitl_mock.estimator.Estimate`.
"""

from __future__ import annotations

import math
from typing import Sequence

from nrd.link.mavlink_ids import MAV_AUTOPILOT_PX4, MAV_FRAME_LOCAL_NED, MAV_TYPE_QUADROTOR
from nrd.core.frames import euler_from_quat

__all__ = ["heartbeat", "attitude", "attitude_quaternion", "local_position_ned", "odometry",
           "extended_sys_state", "sys_status", "battery_status", "rc_channels", "highres_imu", "statustext_chunks",
           "timesync_request", "system_time", "global_position_int", "altitude", "vfr_hud", "attitude_target",
           "position_target_local_ned", "home_position"]

NAN = float("nan")
#: home (AMSL) used for GLOBAL_POSITION_INT / HOME_POSITION (PX4 SITL default home, Zurich)
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
_EARTH_R = 6378137.0


def _ms(t_s: float) -> int:
    return int(t_s * 1000.0) & 0xFFFFFFFF


def _us(t_s: float) -> int:
    return int(t_s * 1e6)


def heartbeat(base_mode: int, custom_mode: int, system_status: int):
    return "HEARTBEAT", dict(type=MAV_TYPE_QUADROTOR, autopilot=MAV_AUTOPILOT_PX4, base_mode=base_mode,
                             custom_mode=custom_mode, system_status=system_status, mavlink_version=3)


def attitude(e):
    roll, pitch, yaw = euler_from_quat(e.quat_wxyz)
    p, q, r = e.omega_frd_radps
    return "ATTITUDE", dict(time_boot_ms=_ms(e.timestamp_s), roll=roll, pitch=pitch, yaw=yaw, rollspeed=p, pitchspeed=q,
                            yawspeed=r)


def attitude_quaternion(e):
    w, x, y, z = e.quat_wxyz
    p, q, r = e.omega_frd_radps
    return "ATTITUDE_QUATERNION", dict(time_boot_ms=_ms(e.timestamp_s), q1=w, q2=x, q3=y, q4=z, rollspeed=p, pitchspeed=q,
                                       yawspeed=r, repr_offset_q=[0.0, 0.0, 0.0, 0.0])


def local_position_ned(e):
    x, y, z = e.pos_ned_m
    vx, vy, vz = e.vel_ned_mps
    return "LOCAL_POSITION_NED", dict(time_boot_ms=_ms(e.timestamp_s), x=x, y=y, z=z, vx=vx, vy=vy, vz=vz)


def odometry(e, reset_counter: int = 0):
    x, y, z = e.pos_ned_m
    vx, vy, vz = e.vel_ned_mps
    p, q, r = e.omega_frd_radps
    cov = [NAN] + [0.0] * 20  # common.xml: unknown covariance = NaN in the first element
    return "ODOMETRY", dict(time_usec=_us(e.timestamp_s), frame_id=MAV_FRAME_LOCAL_NED,
                            child_frame_id=MAV_FRAME_LOCAL_NED, x=x, y=y, z=z, q=list(e.quat_wxyz),
                            vx=vx, vy=vy, vz=vz, rollspeed=p, pitchspeed=q, yawspeed=r, pose_covariance=cov,
                            velocity_covariance=cov, reset_counter=reset_counter, estimator_type=8, quality=0)


def highres_imu(e, accel_frd_mps2):
    ax, ay, az = accel_frd_mps2
    p, q, r = e.omega_frd_radps
    return "HIGHRES_IMU", dict(time_usec=_us(e.timestamp_s), xacc=ax, yacc=ay, zacc=az, xgyro=p, ygyro=q, zgyro=r,
                               xmag=0.2, ymag=0.0, zmag=0.4, abs_pressure=956.0, diff_pressure=0.0,
                               pressure_alt=HOME_ALT_M - e.pos_ned_m[2], temperature=25.0, fields_updated=0x1FFF)


def extended_sys_state(landed_state: int):
    return "EXTENDED_SYS_STATE", dict(vtol_state=0, landed_state=landed_state)


def sys_status(voltage_v: float, current_a: float, remaining_pct: int):
    sensors = 0x3FFFFF
    return "SYS_STATUS", dict(onboard_control_sensors_present=sensors, onboard_control_sensors_enabled=sensors,
                              onboard_control_sensors_health=sensors, load=200, voltage_battery=int(voltage_v * 1000),
                              current_battery=int(current_a * 100), battery_remaining=remaining_pct,
                              drop_rate_comm=0, errors_comm=0, errors_count1=0, errors_count2=0, errors_count3=0,
                              errors_count4=0)


def battery_status(cells: int, voltage_v: float, current_a: float, consumed_mah: float, remaining_pct: int):
    per_cell = int(voltage_v / cells * 1000)
    volts = [per_cell] * min(cells, 10) + [65535] * (10 - min(cells, 10))
    return "BATTERY_STATUS", dict(id=0, battery_function=0, type=1, temperature=32767, voltages=volts,
                                  current_battery=int(current_a * 100), current_consumed=int(consumed_mah),
                                  energy_consumed=-1, battery_remaining=remaining_pct)


def rc_channels(t_s: float, channels_us: Sequence[int], rssi: int = 255):
    ch = list(channels_us)[:18] + [65535] * (18 - min(len(channels_us), 18))
    fields = {f"chan{i + 1}_raw": ch[i] for i in range(18)}
    return "RC_CHANNELS", dict(time_boot_ms=_ms(t_s), chancount=len(channels_us), rssi=rssi, **fields)


def timesync_request(t_s: float):
    """PX4's own 10 Hz TIMESYNC requests (rec. §10): tc1 = 0, ts1 = PX4 boot ns, target 0/0."""
    return "TIMESYNC", dict(tc1=0, ts1=int(round(t_s * 1e9)))  # target fields: extension absent from pymavlink's common


def system_time(t_s: float, unix_offset_s: float = 1.7e9):
    return "SYSTEM_TIME", dict(time_unix_usec=_us(t_s + unix_offset_s), time_boot_ms=_ms(t_s))


def _global(pos_ned_m):
    lat = HOME_LAT_DEG + math.degrees(pos_ned_m[0] / _EARTH_R)
    lon = HOME_LON_DEG + math.degrees(pos_ned_m[1] / (_EARTH_R * math.cos(math.radians(HOME_LAT_DEG))))
    return lat, lon, HOME_ALT_M - pos_ned_m[2]


def global_position_int(e):
    lat, lon, alt = _global(e.pos_ned_m)
    _, _, yaw = euler_from_quat(e.quat_wxyz)
    vx, vy, vz = e.vel_ned_mps
    return "GLOBAL_POSITION_INT", dict(time_boot_ms=_ms(e.timestamp_s), lat=int(lat * 1e7), lon=int(lon * 1e7),
                                       alt=int(alt * 1000), relative_alt=int(-e.pos_ned_m[2] * 1000),
                                       vx=int(vx * 100), vy=int(vy * 100), vz=int(vz * 100),
                                       hdg=int((math.degrees(yaw) % 360.0) * 100))


def home_position():
    return "HOME_POSITION", dict(latitude=int(HOME_LAT_DEG * 1e7), longitude=int(HOME_LON_DEG * 1e7),
                                 altitude=int(HOME_ALT_M * 1000), x=0.0, y=0.0, z=0.0, q=[1.0, 0.0, 0.0, 0.0],
                                 approach_x=0.0, approach_y=0.0, approach_z=0.0)


def altitude(e):
    amsl = HOME_ALT_M - e.pos_ned_m[2]
    return "ALTITUDE", dict(time_usec=_us(e.timestamp_s), altitude_monotonic=amsl, altitude_amsl=amsl,
                            altitude_local=-e.pos_ned_m[2], altitude_relative=-e.pos_ned_m[2], altitude_terrain=NAN,
                            bottom_clearance=NAN)


def vfr_hud(e, throttle: float):
    _, _, yaw = euler_from_quat(e.quat_wxyz)
    vx, vy, vz = e.vel_ned_mps
    return "VFR_HUD", dict(airspeed=math.hypot(vx, vy), groundspeed=math.hypot(vx, vy),
                           heading=int(math.degrees(yaw) % 360.0), throttle=int(throttle * 100),
                           alt=HOME_ALT_M - e.pos_ned_m[2], climb=-vz)


def attitude_target(t_s: float, quat_wxyz, rates_frd, thrust: float, type_mask: int):
    return "ATTITUDE_TARGET", dict(time_boot_ms=_ms(t_s), type_mask=type_mask, q=list(quat_wxyz),
                                   body_roll_rate=rates_frd[0], body_pitch_rate=rates_frd[1],
                                   body_yaw_rate=rates_frd[2], thrust=thrust)


def position_target_local_ned(t_s: float, pos, vel, acc, yaw: float, yaw_rate: float):
    return "POSITION_TARGET_LOCAL_NED", dict(time_boot_ms=_ms(t_s), coordinate_frame=MAV_FRAME_LOCAL_NED, type_mask=0,
                                             x=pos[0], y=pos[1], z=pos[2], vx=vel[0], vy=vel[1], vz=vel[2],
                                             afx=acc[0], afy=acc[1], afz=acc[2], yaw=yaw, yaw_rate=yaw_rate)


def statustext_chunks(severity: int, text: str, text_id: int):
    """STATUSTEXT messages for one text: 50-byte chunks sharing ``id`` (rec. §3)."""
    raw = text.encode("utf-8")
    out = []
    for seq, start in enumerate(range(0, len(raw), 50)):
        out.append(("STATUSTEXT", dict(severity=severity, text=raw[start:start + 50], id=text_id, chunk_seq=seq)))
    return out
