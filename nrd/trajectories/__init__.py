"""Reference trajectories (NED, SI units): the contract, generators and checks.

Pure and deterministic: ``sample(t)`` is a function of t only.  File reading
is confined to :func:`load_waypoints`.
"""

from nrd.trajectories.base import RefSample, Trajectory
from nrd.trajectories.feasibility import FeasibilityReport, LimitCheck, VehicleLimits, check_feasibility
from nrd.trajectories.flatness import FlatBatch, FlatInputs, flat_inputs, flat_inputs_batch, flat_thrust_rate
from nrd.trajectories.placed import PlacedTrajectory, mean_position_ned_m, place
from nrd.trajectories.ramp import RampedTrajectory, ramp_warp
from nrd.trajectories.registry import describe, list_trajectories, make_trajectory, trajectory_aliases, trajectory_table
from nrd.trajectories.sinusoid import SineTerm, SinusoidTrajectory
from nrd.trajectories.waypoints import WaypointTrajectory, load_waypoints, waypoint_times_from_speed

__all__ = [
    "RefSample",
    "Trajectory",
    "SineTerm",
    "SinusoidTrajectory",
    "RampedTrajectory",
    "ramp_warp",
    "PlacedTrajectory",
    "place",
    "mean_position_ned_m",
    "make_trajectory",
    "list_trajectories",
    "trajectory_aliases",
    "describe",
    "trajectory_table",
    "WaypointTrajectory",
    "load_waypoints",
    "waypoint_times_from_speed",
    "FlatInputs",
    "FlatBatch",
    "flat_inputs",
    "flat_inputs_batch",
    "flat_thrust_rate",
    "VehicleLimits",
    "LimitCheck",
    "FeasibilityReport",
    "check_feasibility",
]
