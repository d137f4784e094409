"""Live and replayed views of a flight (rerun-sdk): :class:`RerunView`, :func:`parse_rerun_args`."""

from nrd.viz.rerun_view import ENTITY_PATHS, RerunView, parse_rerun_args

__all__ = ["RerunView", "parse_rerun_args", "ENTITY_PATHS"]
