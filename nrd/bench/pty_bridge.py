"""Two pseudo-terminals joined back to back: a serial cable between two programs on one machine.

What ``socat pty,raw,echo=0,link=A pty,raw,echo=0,link=B`` does (../shared/px4-sitl/README.md, "--serial"),
without socat: two pty pairs, each slave set raw with no echo, and a thread copying every byte read from one
master to the other. PX4 opens one slave as its TELEM2 device, nrd the other as ``--connect PATH:BAUD``; the
symlinks ``link_a`` / ``link_b`` name them. A pty has no baud rate: bytes pass as fast as they are written.
"""

from __future__ import annotations

import os
import select
import threading
import tty
from pathlib import Path
from typing import Optional

__all__ = ["PtyBridge"]


class PtyBridge:
    """``with PtyBridge(dir / "ttyPX4", dir / "ttyNRD") as bridge:`` PX4 on ``bridge.path_a``, nrd on ``path_b``."""

    def __init__(self, link_a: Path | str, link_b: Path | str) -> None:
        self.link_a, self.link_b = Path(link_a), Path(link_b)
        self._fds: list[int] = []
        self._thread: Optional[threading.Thread] = None
        self._stop_r, self._stop_w = -1, -1
        self.bytes_a_to_b = 0
        self.bytes_b_to_a = 0

    @property
    def path_a(self) -> str:
        return str(self.link_a)

    @property
    def path_b(self) -> str:
        return str(self.link_b)

    def start(self) -> "PtyBridge":
        ends = []
        for link in (self.link_a, self.link_b):
            master, slave = os.openpty()
            tty.setraw(slave)  # raw, no echo: bytes pass unchanged both ways
            name = os.ttyname(slave)
            self._fds += [master, slave]  # the slave stays open here, so the master never reads EIO between users
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(name)
            os.set_blocking(master, False)
            ends.append(master)
        self._stop_r, self._stop_w = os.pipe()
        self._thread = threading.Thread(target=self._pump, args=(ends[0], ends[1]), name="pty-bridge", daemon=True)
        self._thread.start()
        return self

    def _pump(self, a: int, b: int) -> None:
        pending = {a: b"", b: b""}  # bytes waiting to be written to that master
        while True:
            wfds = [fd for fd, data in pending.items() if data]
            r, w, _ = select.select([a, b, self._stop_r], wfds, [], 1.0)
            if self._stop_r in r:
                return
            for src in r:
                dst = b if src == a else a
                try:
                    data = os.read(src, 65536)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    continue
                pending[dst] += data
                if src == a:
                    self.bytes_a_to_b += len(data)
                else:
                    self.bytes_b_to_a += len(data)
            for dst in w:
                try:
                    n = os.write(dst, pending[dst])
                    pending[dst] = pending[dst][n:]
                except (BlockingIOError, InterruptedError):
                    pass
                except OSError:
                    pending[dst] = b""

    def stop(self) -> None:
        if self._thread is not None:
            os.write(self._stop_w, b"x")
            self._thread.join(5.0)
            self._thread = None
        for fd in self._fds + [self._stop_r, self._stop_w]:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds, self._stop_r, self._stop_w = [], -1, -1
        for link in (self.link_a, self.link_b):
            if link.is_symlink():
                link.unlink()

    def __enter__(self) -> "PtyBridge":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
