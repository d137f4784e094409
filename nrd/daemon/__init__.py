"""The companion daemon: the tick loop (``loop``)."""

from nrd.daemon.loop import LOG_COLUMNS, Daemon, mission_times

__all__ = ["Daemon", "LOG_COLUMNS", "mission_times"]
