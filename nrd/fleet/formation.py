"""A fleet's formation: each vehicle's trajectory in its own local frame, and the plan over the room.

Vehicle i flies the formation's trajectory (room frame) turned by ``rotation_deg`` about its centre, shifted by
``phase`` periods plus ``time_shift_s`` and moved by ``offset_room_ned_m`` (:func:`nrd.trajectories.placed.place`),
expressed in its local frame: room = local + ``origin_room_ned_m`` (the frames are NED-aligned: nrd.fleet.config).
The plan (:mod:`nrd.fleet.plan`) samples every vehicle's whole mission (:class:`nrd.flight.mission.MissionReference`,
the same reference the mission flies) from its ground point, by default its local origin (where PX4 powered up).
"""

from __future__ import annotations

import math
from typing import Mapping, Optional

from nrd.daemon import mission_times
from nrd.fleet.plan import PlannedVehicle, check_separation_plan
from nrd.flight.mission import MissionReference
from nrd.trajectories import make_trajectory, place

__all__ = ["vehicle_trajectory", "fleet_duration_s", "planned_vehicles", "plan_separation", "separation_planner",
           "placement", "placed_trajectory", "PLACEMENT_KEYS"]


#: the keys of a placement (:func:`placement`, :func:`placed_trajectory`): what a vehicle needs to build its own
#: trajectory (``nrd serve``'s ``fleet_start`` carries it to a vehicle flying on its own computer)
PLACEMENT_KEYS = ("trajectory", "period_s", "scale", "center_room_ned_m", "phase", "time_shift_s", "rotation_deg",
                  "offset_room_ned_m", "origin_room_ned_m")


def placement(fleet, vehicle) -> dict:
    """``vehicle``'s place in the formation as plain numbers and names (JSON-able; :data:`PLACEMENT_KEYS`)."""
    spec, v = fleet.spec, vehicle.spec
    return {"trajectory": v.trajectory or spec.trajectory, "period_s": spec.period_s, "scale": spec.scale,
            "center_room_ned_m": list(spec.center_room_ned_m), "phase": v.phase, "time_shift_s": v.time_shift_s,
            "rotation_deg": v.rotation_deg, "offset_room_ned_m": list(v.offset_room_ned_m),
            "origin_room_ned_m": list(v.origin_room_ned_m)}


def placed_trajectory(p: Mapping) -> object:
    """The trajectory of a placement in the vehicle's local NED frame: the formation's trajectory (room frame) turned
    by ``rotation_deg`` about its centre, shifted by ``phase`` periods + ``time_shift_s``, moved by
    ``offset_room_ned_m``, less ``origin_room_ned_m`` (room = local + origin).  ValueError naming a bad key."""
    unknown = sorted(set(p) - set(PLACEMENT_KEYS))
    if unknown:
        raise ValueError(f"unknown placement key(s) {', '.join(unknown)}; allowed: {', '.join(PLACEMENT_KEYS)}")
    base = make_trajectory(p["trajectory"], period_s=p.get("period_s"), scale=p.get("scale", 1.0),
                           center_ned_m=p.get("center_room_ned_m", (0.0, 0.0, 0.0)))
    offset = tuple(float(o) - float(g) for o, g in zip(p.get("offset_room_ned_m", (0.0, 0.0, 0.0)),
                                                       p.get("origin_room_ned_m", (0.0, 0.0, 0.0))))
    return place(base, phase=float(p.get("phase", 0.0)), time_shift_s=float(p.get("time_shift_s", 0.0)),
                 rotation_rad=math.radians(float(p.get("rotation_deg", 0.0))), offset_ned_m=offset)


def vehicle_trajectory(fleet, vehicle):
    """The trajectory ``vehicle`` (a :class:`nrd.fleet.config.LoadedVehicle`) flies, in its local NED frame."""
    return placed_trajectory(placement(fleet, vehicle))


def fleet_duration_s(fleet, duration_s: Optional[float] = None) -> float:
    """Tracking time: the argument, else the fleet file's, else the configs' ``mission.default_duration_s``."""
    if duration_s is not None:
        return float(duration_s)
    if fleet.spec.duration_s is not None:
        return float(fleet.spec.duration_s)
    return float(fleet.vehicles[0].cfg.mission.default_duration_s)


def planned_vehicles(fleet, duration_s: float, grounds_local: Optional[Mapping[str, tuple]] = None,
                     trajectories: Optional[Mapping[str, object]] = None):
    """One :class:`PlannedVehicle` per vehicle: its mission reference from its ground point (``grounds_local``
    {name: local NED}, default the fleet file's ground point) with take-off at t = 0; ``trajectories`` {name:
    trajectory} already built (default: :func:`vehicle_trajectory` each)."""
    out = []
    for v in fleet.vehicles:
        ground = (grounds_local or {}).get(v.name, v.ground_local_ned_m)
        traj = trajectories[v.name] if trajectories is not None else vehicle_trajectory(fleet, v)
        ref = MissionReference(traj, 0.0, ground, 0.0, mission_times(v.cfg, duration_s))
        out.append(PlannedVehicle(v.name, ref, tuple(v.spec.origin_room_ned_m)))
    return out


def plan_separation(fleet, duration_s: float, grounds_local: Optional[Mapping[str, tuple]] = None):
    """The planned separation (:class:`nrd.fleet.plan.SeparationPlan`) against the fleet's ``min_separation_m``."""
    return separation_planner(fleet, duration_s)(grounds_local)


def separation_planner(fleet, duration_s: float):
    """:func:`plan_separation` for one fleet run, as a function of the ground points (``grounds_local`` as
    there): the trajectories built once and each path after its take-off sampled once (the plan's ``memo``), so
    the live check at the arm gate, inside the fleet's loop, samples only the take-offs."""
    trajs = {v.name: vehicle_trajectory(fleet, v) for v in fleet.vehicles}
    memo: dict = {}

    def check(grounds_local: Optional[Mapping[str, tuple]] = None):
        vehicles = planned_vehicles(fleet, duration_s, grounds_local, trajs)
        return check_separation_plan(vehicles, fleet.spec.min_separation_m, memo=memo)

    return check
