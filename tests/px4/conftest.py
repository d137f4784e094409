"""Fixtures for the tests that fly on real PX4 firmware (PX4 SITL, SIH quadrotor X; ../shared/px4-sitl/README.md).

Every test here is marked ``px4`` and ``slow`` and runs in one xdist group ("px4"), one after another, beside the
other groups. Where ``NRD_PX4_SITL`` is unset or names no PX4 SITL folder, each test is skipped with the reason
(a fresh clone tests itself; ``.ci/run`` sets it to ../shared/px4-sitl). ``px4_sitl`` is a factory: it starts a
fresh PX4 (parameters from the test: ``px4_sitl(SIH_MASS=1.15)``), waits for "Ready for takeoff" and stops it after
the test, keeping its console and .ulg under the test's tmp_path.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from nrd.bench.px4_sitl import Px4Sitl, px4_sitl_unavailable

REPO = Path(__file__).resolve().parents[2]
SIH_CONFIG = str(REPO / "configs" / "sih.yaml")


def pytest_collection_modifyitems(config, items):
    why = px4_sitl_unavailable()
    here = Path(__file__).parent
    for item in items:
        if here in item.path.parents:
            item.add_marker(pytest.mark.px4)
            item.add_marker(pytest.mark.slow)
            if why:
                item.add_marker(pytest.mark.skip(reason=f"real PX4 not available: {why}"))


@pytest.fixture
def px4_sitl(tmp_path):
    """Factory: ``px4 = px4_sitl(serial=None, **params)`` -> a started, ready :class:`Px4Sitl`."""
    started: list[Px4Sitl] = []

    def make(serial: str | None = None, ready: bool = True, **params) -> Px4Sitl:
        px4 = Px4Sitl(run_dir=tmp_path / f"px4-{len(started)}", params=params, serial=serial)
        px4.start()
        started.append(px4)
        if ready:
            px4.wait_ready()
        return px4

    yield make
    for px4 in started:
        px4.stop()


def nrd(*args, timeout=180, **kw) -> subprocess.CompletedProcess:
    """Run ``nrd ARGS`` (this checkout's) and return the finished process."""
    return subprocess.run([sys.executable, "-m", "nrd.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=str(REPO), **kw)


def fly_summary(px4: Px4Sitl, tmp_path: Path, *args, config: str = SIH_CONFIG, connect: str | None = None,
                timeout=180) -> dict:
    """``nrd fly --config sih.yaml --connect PX4 ARGS --json``: the summary (asserting nrd exited 0)."""
    r = nrd("fly", "--config", config, "--connect", connect or px4.connect, "--json", "--log-root",
            str(tmp_path / "runs"), *args, timeout=timeout)
    assert r.returncode == 0, f"nrd fly failed ({r.returncode}):\n{r.stderr[-3000:]}\n{r.stdout[-2000:]}\n" \
                              f"PX4 console tail:\n{px4.console()[-1500:]}"
    return json.loads(r.stdout)
