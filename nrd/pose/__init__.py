"""Pose sources: where the vehicle's pose comes from (the contract: :mod:`nrd.pose.source`).

:data:`POSE_SOURCES` is the registry the config's ``pose.source`` is validated
against: name -> ``"module:Class"``, imported only when built (a mocap client's
dependencies load only if it flies).  A new source is one line here; its class
takes ``(sink, clock, **options)`` and satisfies :class:`~nrd.pose.source.PoseSource`.
"""

from __future__ import annotations

import importlib
from typing import Any, Optional

from nrd.pose.source import (ACCEPTED, REJECT_REASONS, MessagePoseSource, Pose, PoseSink, PoseSource, StreamMark,
                             check_pose)

__all__ = [
    "POSE_SOURCES",
    "POSE_LIBRARIES",
    "pose_source_availability",
    "DEFAULT_POSE_SOURCE",
    "pose_source_names",
    "pose_source_class",
    "make_pose_source",
    "Pose",
    "PoseSink",
    "PoseSource",
    "MessagePoseSource",
    "StreamMark",
    "check_pose",
    "ACCEPTED",
    "REJECT_REASONS",
]

#: registered pose sources: config name -> "module:Class"
POSE_SOURCES: dict[str, str] = {
    "px4": "nrd.pose.px4_odometry:Px4PoseSource",  # PX4's ODOMETRY (LOCAL_POSITION_NED + ATTITUDE_QUATERNION fallback)
    "natnet": "nrd.pose.natnet_source:NatNetPoseSource",  # OptiTrack Motive, the natnet library (nrd[natnet])
    "qtm": "nrd.pose.qtm_source:QtmPoseSource",  # Qualisys QTM RT, qtm-rt (nrd[qtm])
    "vicon": "nrd.pose.vicon_source:ViconPoseSource",  # Vicon DataStream, libmotioncapture's binding (nrd[vicon])
}

#: the client library each source imports (None: nothing beyond nrd) and the install that brings it
POSE_LIBRARIES: dict[str, tuple] = {
    "px4": (None, ""),
    "natnet": ("natnet", "pip install 'nrd[natnet]'"),
    "qtm": ("qtm_rt", "pip install 'nrd[qtm]'"),
    "vicon": ("motioncapture", "pip install 'nrd[vicon]' (built from source on aarch64: docs/mocap.md)"),
}


def pose_source_availability() -> dict[str, Optional[str]]:
    """Name -> None where this install can use the source, else what to install (its library not importable).

    Looks the library up (``importlib.util.find_spec``), never imports it (some are slow or open devices)."""
    import importlib.util

    out: dict[str, Optional[str]] = {}
    for name in POSE_SOURCES:
        module, install = POSE_LIBRARIES.get(name, (None, ""))
        try:
            found = module is None or importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        out[name] = None if found else f"{module} not installed: {install}"
    return out


#: the source that flies when the config names none: PX4's own estimate
DEFAULT_POSE_SOURCE = "px4"


def pose_source_names() -> tuple[str, ...]:
    """Names ``pose.source`` may take."""
    return tuple(POSE_SOURCES)


def pose_source_class(name: str) -> type:
    """The class registered as ``name``; ValueError naming the registered ones for any other."""
    try:
        target = POSE_SOURCES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown pose source {name!r}; registered: {', '.join(POSE_SOURCES)}") from None
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def make_pose_source(name: str, sink: PoseSink, clock: Any, **options: Any) -> PoseSource:
    """Build the source registered as ``name``, handing its poses to ``sink``."""
    return pose_source_class(name)(sink, clock, **options)
