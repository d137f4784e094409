"""MAVLink 2 message signing for nrd, ``nrd kill`` and sitl_mock: the key file and the persisted timestamp.

MAVLink 2 signing (mavlink.io "Message Signing"): a 32-byte secret key shared by both ends; every frame carries a
48-bit timestamp in 10 us units since 2015-01-01 and a truncated SHA-256 over key, header, payload, CRC and
timestamp.  A receiver refuses a frame whose timestamp is not newer than the last one it accepted from that
stream, so a signer must never reuse a timestamp: not after a restart, nor on a Raspberry Pi whose clock starts in
1970 before NTP.  Hence:

* **Key file** (:func:`load_key`): 64 hex digits (what ``nrd keygen`` writes; whitespace ignored) or 32 raw bytes.
  Refused unless only its owner can read it (mode 0600 or stricter): a key others can read signs for them too.
* **Timestamp file** (:class:`TimestampStore`): ``<key file>.timestamp`` holds the last timestamp this key signed
  with.  A signer starts at ``max(wall clock, stored + 1 s)`` and writes its timestamp back (atomically) when it
  stops, and every :data:`PERSIST_EVERY_S` while it runs.  pymavlink advances the timestamp by one unit (10 us)
  per signed frame, so the +1 s covers 100,000 frames signed after the last write: a crash cannot make the next
  start reuse a timestamp (nrd signs ~120 frames/s: 14 min of them).
* **PX4**: give it the same key with MAV_CMD / SETUP_SIGNING (message 256: target ids, key, initial timestamp),
  sent once over a trusted link (USB), then set MAV_SIGN_CFG = 1 (signing on all links but USB) or 2; see the
  README ("MAVLink 2 signing").  nrd does not send SETUP_SIGNING itself: the key goes into the autopilot once, not
  over the link it protects.
"""

from __future__ import annotations

import os
import secrets
import stat
import time
from pathlib import Path
from typing import Optional

from nrd.link.codec import signing_timestamp_from_unix

__all__ = ["PERSIST_EVERY_S", "SigningKeyError", "load_key", "write_new_key", "TimestampStore", "timestamp_path"]

#: how often a running signer writes its timestamp back, s
PERSIST_EVERY_S = 10.0
_ONE_S = 100_000  # 10 us units


class SigningKeyError(ValueError):
    """A key file that cannot be used (named, with the fix)."""


def load_key(path: str | os.PathLike) -> bytes:
    """The 32-byte key in ``path`` (module docstring); :class:`SigningKeyError` naming the problem and the fix."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise SigningKeyError(f"{p}: no such signing key file; make one with `nrd keygen --out {p}`") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(f"{p}: not a regular file; a signing key file holds 64 hex digits")
    if st.st_mode & 0o077:
        raise SigningKeyError(f"{p}: readable by others (mode {stat.S_IMODE(st.st_mode):04o}); a signing key must be "
                              f"private to its owner: chmod 600 {p}")
    raw = p.read_bytes()
    if len(raw) == 32:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    try:
        key = bytes.fromhex("".join(text.split()))
    except ValueError:
        key = b""
    if len(key) != 32:
        raise SigningKeyError(f"{p}: not a signing key (expected 64 hex digits or 32 bytes, found "
                              f"{len(raw)} bytes); make one with `nrd keygen --out {p}`")
    return key


def write_new_key(path: str | os.PathLike, *, force: bool = False) -> bytes:
    """A new random key (``secrets``) written to ``path`` as 64 hex digits, mode 0600; refuses to overwrite."""
    p = Path(path)
    if p.exists() and not force:
        raise SigningKeyError(f"{p} exists; a new key would lock out every autopilot set up with the old one. "
                              "Pass --force to replace it")
    key = secrets.token_bytes(32)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(key.hex() + "\n")
    os.replace(tmp, p)
    os.chmod(p, 0o600)
    return key


def timestamp_path(key_path: str | os.PathLike) -> Path:
    p = Path(key_path)
    return p.with_name(p.name + ".timestamp")


class TimestampStore:
    """The last signing timestamp used with one key (module docstring)."""

    def __init__(self, key_path: str | os.PathLike, clock=time.time) -> None:
        self.path = timestamp_path(key_path)
        self.clock = clock
        self._last_write = -float("inf")
        self.failures = 0  #: writes that failed (save returned False)
        self.last_error: Optional[str] = None  #: why the last one failed

    def stored(self) -> Optional[int]:
        try:
            return int(self.path.read_text(encoding="ascii").strip())
        except (OSError, ValueError):
            return None

    def start(self) -> int:
        """The timestamp to start signing with: after the wall clock and after anything this key signed before."""
        now = signing_timestamp_from_unix(self.clock())
        last = self.stored()
        return max(now, (last + _ONE_S) if last is not None else 0)

    def save(self, timestamp: int, *, force: bool = True) -> bool:
        """Write ``timestamp`` back (atomically; never lowers what is stored); rate-limited unless ``force``.

        A write that fails (a full or read-only disk: ENOSPC, EFBIG, EROFS, EIO) never reaches the caller's flight
        (#25 row 9): the partial temporary file is removed, :attr:`last_error` says why, False is returned; the
        stored timestamp stays the older one, and a restart still starts after the wall clock."""
        t = time.monotonic()
        if not force and t - self._last_write < PERSIST_EVERY_S:
            return True
        last = self.stored()
        value = max(int(timestamp), last or 0)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(f"{value}\n")
            os.replace(tmp, self.path)
        except OSError as exc:
            self.failures += 1
            self.last_error = f"{exc.strerror or exc} ({self.path})"
            try:
                os.unlink(tmp)
            except OSError:
                pass
            return False
        self._last_write = t
        return True
