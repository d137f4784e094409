"""Real PX4 firmware (SITL, SIH quadrotor X) as a process, for the tests and benchmarks that fly on it.

The folder is the prebuilt autopilot of ``../shared/px4-sitl`` (its README): ``start RUN_DIR [--instance N]
[--serial DEV[:BAUD]]`` returns once PX4's start-up script has run, ``stop RUN_DIR`` ends it. Instance N is
system id N + 1; its offboard link sends from UDP 14580 + N to 127.0.0.1:14540 + N (so nrd connects with
``udpin:127.0.0.1:<14540 + N>``); ``PX4_PARAM_<NAME>=VALUE`` in the environment sets a parameter at boot (PX4's
own mechanism: SIH_MASS, SIH_KDV, SIH_WIND_N, MC_ROLLRATE_K, ...).

Where the folder is: ``NRD_PX4_SITL`` (``.ci/run`` sets it to ``../shared/px4-sitl`` where that exists).
Several PX4s run side by side (the benches, pytest-xdist workers, another checkout): each takes an instance
number under an exclusive ``flock`` on ``$TMPDIR/nrd-px4-instance-N.lock`` and only where its UDP ports are free,
held for its lifetime, so two users never start the same instance.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Optional

__all__ = ["ENV_VAR", "Px4Sitl", "Px4SitlError", "px4_sitl_root", "px4_sitl_unavailable", "MAX_INSTANCES",
           "px4_instances"]

#: the environment variable naming the prebuilt PX4 SITL folder (the one with ``start`` and ``stop``)
ENV_VAR = "NRD_PX4_SITL"
#: instances tried when allocating one (PX4's own scripts allow many; 2 cores fit a few)
MAX_INSTANCES = 16
_READY = "Ready for takeoff"
_UP = "Startup script returned successfully"
_PARAM_NAME = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")


class Px4SitlError(RuntimeError):
    """PX4 SITL could not be started or did not come up (the message has the end of its console log)."""


def px4_sitl_unavailable(env: Optional[Mapping[str, str]] = None) -> Optional[str]:
    """Why real PX4 cannot be run here (a sentence naming ``NRD_PX4_SITL`` and the fix), or None if it can."""
    env = os.environ if env is None else env
    value = env.get(ENV_VAR, "").strip()
    if not value:
        return (f"{ENV_VAR} is not set: point it at a prebuilt PX4 SITL folder with start/stop "
                "(.ci/run sets it to ../shared/px4-sitl)")
    root = Path(value).expanduser()
    for name in ("start", "stop", "bin/px4"):
        p = root / name
        if not p.is_file():
            return f"{ENV_VAR}={value}: {p} is missing (expected a prebuilt PX4 SITL folder with start, stop, bin/px4)"
        if not os.access(p, os.R_OK):
            return f"{ENV_VAR}={value}: {p} cannot be read"
    return None


def px4_sitl_root(env: Optional[Mapping[str, str]] = None) -> Path:
    """The PX4 SITL folder from ``NRD_PX4_SITL``; :class:`Px4SitlError` naming the fix where it is unusable."""
    why = px4_sitl_unavailable(env)
    if why:
        raise Px4SitlError(why)
    env = os.environ if env is None else env
    return Path(env[ENV_VAR].strip()).expanduser().resolve()


def _udp_port_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def _instance_ports(n: int) -> tuple[int, ...]:
    """The UDP ports instance n binds or is sent to (its README: offboard 14580+n -> 14540+n, GCS 18570+n)."""
    return (14540 + n, 14580 + n, 18570 + n)


@dataclass
class Px4Sitl:
    """One PX4 SITL process: ``with Px4Sitl(run_dir=..., params={"SIH_MASS": 1.15}) as px4: px4.connect``.

    ``instance=None`` allocates a free one (module docstring). ``serial`` adds an onboard MAVLink link on a
    serial device (one end of a pty pair), as on a flight controller's TELEM2.
    """

    run_dir: Path
    params: Mapping[str, float] = field(default_factory=dict)
    instance: Optional[int] = None
    serial: Optional[str] = None
    root: Optional[Path] = None
    timeout_s: float = 30.0
    pid: Optional[int] = field(default=None, init=False)
    _lock_fd: Optional[int] = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.run_dir = Path(self.run_dir)
        for name, value in self.params.items():
            if not _PARAM_NAME.match(str(name)):
                raise Px4SitlError(f"PX4 parameter name {name!r} is not a PX4 parameter name (A-Z, 0-9, _; <= 16)")
            float(value)
        if self.root is None:
            self.root = px4_sitl_root()

    # ------------------------------------------------------------------ lifecycle

    @property
    def connect(self) -> str:
        """nrd's ``--connect`` for this instance's offboard link."""
        return f"udpin:127.0.0.1:{14540 + int(self.instance)}"

    @property
    def system_id(self) -> int:
        return int(self.instance) + 1

    @property
    def log_path(self) -> Path:
        return self.run_dir / "px4.log"

    def console(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def ulogs(self) -> list[Path]:
        """The .ulg files PX4's logger wrote (newest last)."""
        return sorted((self.run_dir / "rootfs" / "log").rglob("*.ulg"), key=lambda p: p.stat().st_mtime)

    def _allocate(self) -> None:
        lock_dir = Path(tempfile.gettempdir())
        wanted = [self.instance] if self.instance is not None else list(range(MAX_INSTANCES))
        for n in wanted:
            fd = os.open(lock_dir / f"nrd-px4-instance-{n}.lock", os.O_RDWR | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            if all(_udp_port_free(p) for p in _instance_ports(n)):
                self.instance, self._lock_fd = n, fd
                return
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
        which = f"instance {self.instance}" if self.instance is not None else f"any of instances 0-{MAX_INSTANCES - 1}"
        raise Px4SitlError(f"PX4 SITL: {which} is taken (lock held or UDP ports 14540+N / 14580+N / 18570+N in use):"
                           " stop the other PX4 (../shared/px4-sitl/stop RUN_DIR) or pick another --instance")

    def start(self) -> "Px4Sitl":
        self._allocate()
        env = dict(os.environ)
        env.update({f"PX4_PARAM_{k}": repr(float(v)) if not float(v).is_integer() else str(int(v))
                    for k, v in self.params.items()})
        cmd = ["bash", str(self.root / "start"), str(self.run_dir), "--instance", str(self.instance),
               "--timeout", str(int(self.timeout_s))]
        if self.serial:
            cmd += ["--serial", self.serial]
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=self.timeout_s + 15)
        if r.returncode != 0:
            self._release()
            raise Px4SitlError(f"PX4 SITL did not start ({' '.join(cmd)}): {(r.stderr or r.stdout).strip()[-1500:]}")
        try:
            self.pid = int((self.run_dir / "px4.pid").read_text().strip())
        except (OSError, ValueError) as e:
            self._release()
            raise Px4SitlError(f"PX4 SITL started but wrote no pid file in {self.run_dir}: {e}") from e
        return self

    def wait_ready(self, timeout_s: float = 20.0) -> float:
        """Block until commander says "Ready for takeoff" (pre-arm checks pass, EKF2 has a heading); seconds waited."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if _READY in self.console():
                return time.monotonic() - t0
            if not self.alive():
                raise Px4SitlError(f"PX4 SITL exited before it was ready; console tail: {self.console()[-1500:]}")
            time.sleep(0.1)
        raise Px4SitlError(f"PX4 SITL not ready for takeoff within {timeout_s:.0f} s; console tail: "
                           f"{self.console()[-1500:]}")

    def alive(self) -> bool:
        if self.pid is None:
            return False
        try:
            os.kill(self.pid, 0)
        except OSError:
            return False
        return True

    def pause(self) -> None:
        """SIGSTOP the autopilot (a host stall: its clock and every stream stop)."""
        if self.pid is not None:
            os.kill(self.pid, signal.SIGSTOP)

    def resume(self) -> None:
        if self.pid is not None:
            os.kill(self.pid, signal.SIGCONT)

    def stop(self) -> None:
        if self.pid is not None:
            try:
                os.kill(self.pid, signal.SIGCONT)
            except OSError:
                pass
            subprocess.run(["bash", str(self.root / "stop"), str(self.run_dir)], capture_output=True, timeout=20)
            self.pid = None
        self._release()

    def _release(self) -> None:
        if self._lock_fd is not None:
            try:
                fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            finally:
                os.close(self._lock_fd)
                self._lock_fd = None

    def __enter__(self) -> "Px4Sitl":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


@contextlib.contextmanager
def px4_instances(n: int, run_dir: Path, **params):
    """``n`` fresh PX4 SITL instances side by side (each its own free instance number, system id, ports and run
    directory ``run_dir/px4-I``), every one ready for takeoff; all stopped on the way out."""
    started = [Px4Sitl(run_dir=Path(run_dir) / f"px4-{i}", params=dict(params)) for i in range(int(n))]
    try:
        for p in started:
            p.start()
        for p in started:
            p.wait_ready()
        yield started
    finally:
        for p in started:
            p.stop()
