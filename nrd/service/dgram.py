"""The one AF_UNIX datagram socket an sd_notify or journal sender owns: opened lazily, closed idempotently."""

from __future__ import annotations

import socket
from typing import Optional

__all__ = ["UnixDatagramSender"]


class UnixDatagramSender:
    """Base of :class:`nrd.service.sdnotify.SystemdNotifier` and :class:`nrd.service.journal.JournalWriter`."""

    _sock: Optional[socket.socket] = None

    def _socket(self) -> socket.socket:
        if self._sock is None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)
        return self._sock

    def close(self) -> None:
        """Close the socket (idempotent); a later send opens it again."""
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
