"""The control socket of ``nrd serve`` (server) and ``nrd ctl`` (client): a Unix stream socket, mode 0660.

Where (:func:`control_socket_path`): ``service.control_socket`` when set; else ``$RUNTIME_DIRECTORY/ctl.sock``
(systemd's ``RuntimeDirectory=nrd/%i`` sets it: ``/run/nrd/<instance>/ctl.sock``); else ``ctl.sock`` in nrd's
runtime directory (:func:`nrd.app.runtime.runtime_dir`).  Permissions are the file system's: the socket is 0660,
so the service's user and group may command it, nobody else.  There is no network listener.

The protocol is :mod:`nrd.service.protocol`: one request line, one answer line.

Many clients at once (#25 row 14: 200 simultaneous ``nrd ctl status``): the server listens with a backlog of
:data:`LISTEN_BACKLOG` (the kernel caps it at ``net.core.somaxconn``, 4096 on Linux >= 5.4; asyncio's default
is 100), and a client whose connect finds the listen queue full anyway (``EAGAIN`` on an AF_UNIX stream socket,
connect(2)) retries with a bounded exponential backoff (:data:`CONNECT_BACKOFF_S`, doubling up to
:data:`CONNECT_BACKOFF_MAX_S`) until its own ``timeout_s``: a busy service is late, never "unavailable".
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import stat
import time
from pathlib import Path
from typing import Callable, Mapping, Optional

from nrd.service.protocol import MAX_REQUEST_BYTES, RequestError, encode, parse_request

__all__ = ["ControlServer", "control_socket_path", "instance_socket_path", "ctl_request", "SOCKET_MODE",
           "ControlUnavailable"]

SOCKET_MODE = 0o660
SOCKET_NAME = "ctl.sock"
#: listen(2) backlog of the control socket (module docstring)
LISTEN_BACKLOG = 4096
#: a client's first wait after EAGAIN on connect, s, doubled each retry up to CONNECT_BACKOFF_MAX_S
CONNECT_BACKOFF_S = 0.005
CONNECT_BACKOFF_MAX_S = 0.2


class ControlUnavailable(OSError):
    """No ``nrd serve`` answers on the socket (its message says where it looked and what to do)."""


def control_socket_path(configured: Optional[str] = None, env: Optional[Mapping[str, str]] = None) -> Path:
    """The socket path ``nrd serve`` listens on (module docstring)."""
    env = os.environ if env is None else env
    if configured:
        return Path(configured)
    if env.get("RUNTIME_DIRECTORY"):
        return Path(env["RUNTIME_DIRECTORY"].split(":")[0]) / SOCKET_NAME
    from nrd.app.runtime import runtime_dir

    return runtime_dir() / SOCKET_NAME


def instance_socket_path(instance: str) -> Path:
    """The socket of systemd instance ``nrd@INSTANCE`` (RuntimeDirectory=nrd/%i)."""
    return Path("/run/nrd") / instance / SOCKET_NAME


class ControlServer:
    """Serves ``handler(request) -> answer dict`` on a Unix socket; the handler runs on the event loop."""

    def __init__(self, path: Path, handler: Callable, *, timeout_s: float = 2.0) -> None:
        self.path = Path(path)
        self.handler = handler
        self.timeout_s = timeout_s
        self._server: Optional[asyncio.AbstractServer] = None
        self.requests = 0

    async def start(self) -> None:
        """Listen; a stale socket file (nobody answers) is replaced, a live one is an error naming it, and anything
        else at the path is never touched (it unlinked any file there: as root ``--socket /etc/passwd`` deleted it)."""
        try:
            mode = self.path.lstat().st_mode
        except OSError:
            mode = None
        if mode is not None and not stat.S_ISSOCK(mode):
            raise OSError(f"the control socket path {self.path} exists and is not a socket (a "
                          f"{'directory' if stat.S_ISDIR(mode) else 'symlink' if stat.S_ISLNK(mode) else 'file'}); "
                          "nrd leaves it alone: pass --socket NEW_PATH or set service.control_socket")
        if self.path.exists() or self.path.is_symlink():
            if _answers(self.path):
                raise OSError(f"another nrd serve answers on {self.path}; stop it first (systemctl stop nrd@...) "
                              "or set service.control_socket to another path")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists() or self.path.is_symlink():
                self.path.unlink()
            self._server = await asyncio.start_unix_server(self._client, path=str(self.path),
                                                             backlog=LISTEN_BACKLOG)
            os.chmod(self.path, SOCKET_MODE)
        except OSError as exc:
            raise OSError(f"cannot create the control socket {self.path}: {exc.strerror or exc}; pass --socket PATH "
                          "or set service.control_socket to a writable place") from None

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            try:
                await asyncio.wait_for(self._server.wait_closed(), 1.0)
            except (asyncio.TimeoutError, Exception):
                pass
            self._server = None
            try:
                self.path.unlink()
            except OSError:
                pass

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            try:
                line = await asyncio.wait_for(reader.readline(), self.timeout_s)
            except (asyncio.TimeoutError, asyncio.LimitOverrunError, ValueError):
                line = b"\0" * (MAX_REQUEST_BYTES + 1)
            try:
                answer = self.handler(parse_request(line.strip()))
            except RequestError as exc:
                answer = {"ok": False, "error": str(exc)}
            except Exception as exc:  # the service never dies of a request; the client hears why
                answer = {"ok": False, "error": f"internal error handling the request: {type(exc).__name__}: {exc}"}
            self.requests += 1
            writer.write(encode(answer))
            await asyncio.wait_for(writer.drain(), self.timeout_s)
        except (OSError, asyncio.TimeoutError):
            pass
        finally:
            writer.close()


def _answers(path: Path) -> bool:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(0.5)
    try:
        s.connect(str(path))
        return True
    except OSError:
        return False
    finally:
        s.close()


def ctl_request(path: Path, request: dict, timeout_s: float = 5.0) -> dict:
    """Send one request, return the answer (blocking; the client side of ``nrd ctl``)."""
    path = Path(path)
    deadline = time.monotonic() + timeout_s
    s = _connect(path, deadline)
    s.settimeout(max(deadline - time.monotonic(), 0.01))
    try:
        s.sendall((json.dumps(request) + "\n").encode("utf-8"))
        chunks = []
        while True:
            data = s.recv(65536)
            if not data:
                break
            chunks.append(data)
    except socket.timeout:
        raise ControlUnavailable(f"nrd serve on {path} did not answer within {timeout_s:g} s") from None
    except OSError as exc:
        raise ControlUnavailable(f"nrd serve on {path} dropped the request ({exc.strerror or exc})") from None
    finally:
        s.close()
    text = b"".join(chunks).decode("utf-8", errors="replace").strip()
    try:
        answer = json.loads(text)
    except json.JSONDecodeError:
        raise ControlUnavailable(f"nrd serve on {path} sent an unreadable answer: {text[:200]!r}") from None
    if not isinstance(answer, dict):
        raise ControlUnavailable(f"nrd serve on {path} sent an unexpected answer: {text[:200]!r}")
    return answer


def _connect(path: Path, deadline: float) -> socket.socket:
    """A connected socket; EAGAIN (the listen queue full) retried with the bounded backoff until ``deadline``."""
    wait = CONNECT_BACKOFF_S
    while True:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(max(deadline - time.monotonic(), 0.01))
        try:
            s.connect(str(path))
            return s
        except BlockingIOError:  # EAGAIN / EWOULDBLOCK: the service is busy, not gone
            s.close()
            left = deadline - time.monotonic()
            if left <= 0:
                raise ControlUnavailable(f"nrd serve on {path} is busy: its listen queue stayed full until the "
                                         "timeout; retry, or pass a longer --timeout") from None
            time.sleep(min(wait, left))
            wait = min(2 * wait, CONNECT_BACKOFF_MAX_S)
        except FileNotFoundError:
            s.close()
            raise ControlUnavailable(f"no nrd serve control socket at {path}: is the service running (systemctl "
                                     "status nrd@NAME)? pass --socket PATH or --instance NAME") from None
        except PermissionError:
            s.close()
            raise ControlUnavailable(f"permission denied on {path} (mode 0660): run as the service's user or a "
                                     "member of its group (usermod -a -G nrd $USER)") from None
        except socket.timeout:
            s.close()
            raise ControlUnavailable(f"nrd serve on {path} did not accept the connection in time") from None
        except OSError as exc:
            s.close()
            raise ControlUnavailable(f"no nrd serve answers on {path} ({exc.strerror or exc}); is it running?") \
                from None
