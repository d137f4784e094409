"""A disk that fills on cue, for the flight log's write-failure tests (#25 row 9): injected as the ``open`` of
:mod:`nrd.records.flightlog`, so no real disk is filled."""

from __future__ import annotations

import builtins
import errno
import threading

__all__ = ["FullDisk"]


class FullDisk:
    """Files whose writes raise ENOSPC once ``full`` (set when the watched text is written, or by hand)."""

    def __init__(self, fill_on: bytes = b'"track"') -> None:
        self.fill_on = fill_on
        self.full = threading.Event()
        self.refused = 0

    def open(self, path, mode="r", *args, **kw):
        f = builtins.open(path, mode, *args, **kw)
        return f if "r" in mode and "+" not in mode else _FullFile(f, self)


class _FullFile:
    def __init__(self, f, disk: FullDisk) -> None:
        self._f, self._disk = f, disk

    def write(self, data):
        if self._disk.full.is_set():
            self._disk.refused += 1
            raise OSError(errno.ENOSPC, "No space left on device")
        raw = data.encode() if isinstance(data, str) else bytes(data)
        if self._disk.fill_on in raw:
            self._disk.full.set()  # this write lands; every later one fails
        return self._f.write(data)

    def flush(self):
        if self._disk.full.is_set():
            raise OSError(errno.ENOSPC, "No space left on device")
        return self._f.flush()

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()
