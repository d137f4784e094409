"""Which path the nonlinear predictor runs: numba's machine code or the plain-Python reference (issue #27).

* ``numba`` (a dependency where it ships wheels: x86_64, aarch64/arm64, Python < 3.15): the array kernels of
  :mod:`nrd.control.kernels` (the predictor, nr-plus's rung, its latency compensation, disturbance observer, thrust-gain
  and rate-lag estimator steps, its actuator model), compiled once and kept in numba's on-disk cache, so a start
  loads it (tens of ms) instead of compiling it again (seconds).  The cache is ``NUMBA_CACHE_DIR`` when set,
  else ``$XDG_CACHE_HOME/nrd/numba`` (``~/.cache/nrd/numba``), else a per-user directory under the system's
  temporary directory; with none of them writable it compiles at every start, uncached.
* ``python``: :func:`nrd.control.nonlinear_predictor.rk4_outputs` and ``solve4`` (plain floats), where numba
  is not installed (32-bit ARM: no wheels), fails to import or compile, or ``NRD_COMPILED=0`` asks for it.

The choice is made once, at the first nonlinear predictor, and never changes in a process;
:func:`backend` says which and why (``nrd doctor``'s ``compiled_kernels`` check, summary.json's
``controller_backend``).  Both paths agree to rounding (tests/unit/test_compiled_kernels.py).
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

__all__ = ["Backend", "backend", "kernels", "cache_dir", "warm_up", "predictor_path"]

#: NRD_COMPILED=0 (or off, no, false) forces the plain-Python path
ENV_SWITCH = "NRD_COMPILED"


@dataclass(frozen=True)
class Backend:
    """The path the nonlinear predictor runs and why."""

    name: str  #: "numba" or "python"
    reason: str  #: one line: the version and cache, or why not compiled
    load_s: float  #: wall time to import numba and compile or load the kernel (0 for python)

    def as_dict(self) -> dict:
        return {"name": self.name, "reason": self.reason, "load_s": round(self.load_s, 3)}


_state: dict = {}


def cache_dir(environ=os.environ) -> Optional[Path]:
    """The first writable directory for numba's cache (module docstring), created; None if there is none."""
    candidates = []
    if environ.get("NUMBA_CACHE_DIR"):
        candidates.append(Path(environ["NUMBA_CACHE_DIR"]))
    xdg = environ.get("XDG_CACHE_HOME")
    home = environ.get("HOME")
    if xdg:
        candidates.append(Path(xdg) / "nrd" / "numba")
    elif home:
        candidates.append(Path(home) / ".cache" / "nrd" / "numba")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    candidates.append(Path(tempfile.gettempdir()) / f"nrd-numba-{uid}")
    for d in candidates:
        try:
            d.mkdir(parents=True, exist_ok=True)
            probe = d / f".probe-{os.getpid()}"
            probe.write_bytes(b"")
            probe.unlink()
            return d
        except OSError:
            continue
    return None


def _disabled(environ) -> bool:
    return environ.get(ENV_SWITCH, "").strip().lower() in ("0", "off", "no", "false")


def _load(environ) -> tuple[Backend, Optional[Callable]]:
    if _disabled(environ):
        return Backend("python", f"{ENV_SWITCH}={environ.get(ENV_SWITCH)} asks for the plain-Python path", 0.0), None
    t0 = time.perf_counter()
    d = cache_dir(environ)
    if d is not None:
        os.environ["NUMBA_CACHE_DIR"] = str(d)  # read by numba at its import, and by kernels (cache or not)
    else:
        os.environ.pop("NUMBA_CACHE_DIR", None)
    try:
        import numba
    except ImportError as exc:
        return Backend("python", f"numba is not installed ({exc}); pip install numba for the compiled path "
                                 "(wheels: x86_64, aarch64)", 0.0), None
    except Exception as exc:  # a broken install must not stop a flight: the reference path flies
        return Backend("python", f"numba failed to import: {type(exc).__name__}: {exc}", 0.0), None
    try:
        import numpy as np

        from nrd.control import kernels

        warm_up(kernels)
    except Exception as exc:
        return Backend("python", f"numba {numba.__version__} could not compile the kernel: "
                                 f"{type(exc).__name__}: {exc}", 0.0), None
    cache = f"cache {d}" if d is not None else "no writable cache directory: compiled at every start"
    return Backend("numba", f"numba {numba.__version__}, {cache}", time.perf_counter() - t0), kernels


def warm_up(kernels) -> None:
    """Compile (or load from the cache) every kernel now, on the types the controller passes, so that no
    tick pays for it."""
    import numpy as np

    n, p = 5, 2
    z4, out = np.zeros(4), np.zeros(17)
    steps = np.array([2, 2, 2, 2], dtype=np.int64)
    u = np.array([9.81, 0.0, 0.0, 0.0])
    tab = np.zeros((64, 7))
    tab[:, 0] = 9.81
    kernels.predict_solve(np.zeros(9), u, np.zeros((n, 4)), np.ones((n, 4)), 0.1, steps, 1.0, 9.81,
                          np.zeros((n, 3)), z4, out)
    kernels.rung_solve(np.zeros(9), u, 0.1, 0.01, tab, 0, 0.01, np.zeros((n, 4)), z4, np.linspace(0.0, 0.2, n),
                       np.zeros((n, 4), dtype=np.bool_), z4 - 1.0, z4 + 20.0, True, True, True,
                       np.zeros((4, n, n)), z4, z4 + 0.01, z4, u, np.full((4, p), np.inf), np.zeros((4, p)),
                       np.zeros(4, dtype=np.int64), np.zeros(3), True, np.zeros(3), True, np.ones((n, 4)), 0.1,
                       steps, 1.0, 9.81, z4, out)
    kernels.propagate(np.zeros(9), np.tile(u, (3, 1)), 0.02, 1, 1.0, 9.81, np.zeros(9))
    kernels.rate_lag_step(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(3), np.ones((3, 2)), 0.0, 0.01,
                          np.array([0.005, 0.1, 0.005, 0.1]), 1, 1, 0.0, 0.0, 0.0, 0.0, 0.5, 0.01, 1)
    kernels.observer_step(np.zeros(12), np.ones(18), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.81, 0.01, True)
    kernels.thrust_gain_step(0.0, 0.0, 0.0, 9.81, 0.01, 0.0, 1.0, 1.0, 9.81, 0.0, 2.0, 0.01, 0.3)
    st, hte, hc = np.array([0.0, 9.81, 0.0, 0.0, 0.0]), np.full((4, 4), np.inf), np.zeros((4, 4))
    hn, pt, pw, pm = np.ones(4, dtype=np.int64), np.zeros(4), np.zeros((4, 4)), np.zeros(2, dtype=np.int64)
    kernels.act_command(hte, hc, hn, z4, 0.01, u)
    kernels.act_peek(st, hte, hc, hn, z4 + 0.05, 0.02, z4.copy())
    kernels.act_move(st, hte, hc, hn, z4 + 0.05, pt, pw, pm, 0.02, z4.copy(), False)
    kernels.act_applied_at(st, hte, hc, hn, z4 + 0.05, pt, pw, pm, 0.01, z4.copy())
    kernels.act_applied_many(st, hte, hc, hn, z4 + 0.05, pt, pw, pm, np.array([0.0, 0.01, 0.02]), np.empty((3, 4)))


def _ensure(environ=os.environ) -> None:
    if "backend" not in _state:
        b, k = _load(environ)
        _state["backend"], _state["kernel"] = b, k


def backend() -> Backend:
    """The path this process runs (decided at the first call, module docstring)."""
    _ensure()
    return _state["backend"]


def kernels():
    """The compiled :mod:`nrd.control.kernels` (``predict_solve``, ``rung_solve``), or None on the
    plain-Python path."""
    _ensure()
    return _state["kernel"]


def predictor_path(predictor) -> dict:
    """{"path", "reason"}: what a predictor object runs (summary.json's ``controller_backend``):
    ``numba`` (its kernels compiled), ``python`` (the plain-Python reference; ``reason`` says why), or
    ``numpy`` (the linear predictor: closed-form matrices, nothing to compile)."""
    if getattr(predictor, "kind", None) == "linear":
        return {"path": "numpy", "reason": "the linear predictor is closed-form numpy: nothing to compile"}
    if getattr(predictor, "compiled", False):
        return {"path": "numba", "reason": backend().reason}
    b = backend()
    why = b.reason if b.name == "python" else "compiled=False: the reference path asked for"
    return {"path": "python", "reason": why}
