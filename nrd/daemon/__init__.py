"""The companion daemon: the tick loop (``loop``)."""

from nrd.daemon.loop import LOG_COLUMNS, Daemon

__all__ = ["Daemon", "LOG_COLUMNS"]
