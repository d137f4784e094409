"""nrd.bench.px4_sitl (the launcher of real PX4 SITL) and nrd.bench.pty_bridge, without PX4: a stand-in folder whose
start/stop scripts keep a sleeping process, as ../shared/px4-sitl's keep PX4 (its README: RUN_DIR/px4.pid)."""

from __future__ import annotations

import os
import select
import time

import pytest

from nrd.bench.pty_bridge import PtyBridge
from nrd.bench.px4_sitl import Px4Sitl, Px4SitlError, px4_sitl_root, px4_sitl_unavailable

START = """#!/bin/bash
RUN=$1; shift
rm -rf "$RUN"; mkdir -p "$RUN"
echo "$@" > "$RUN/args"; env | grep '^PX4_PARAM_' | sort > "$RUN/params"
sleep 60 > /dev/null 2>&1 < /dev/null & echo $! > "$RUN/px4.pid"
echo "Ready for takeoff" > "$RUN/px4.log"
"""
STOP = """#!/bin/bash
kill "$(cat "$1/px4.pid")" 2>/dev/null; rm -f "$1/px4.pid"
"""


@pytest.fixture
def fake_root(tmp_path):
    root = tmp_path / "px4-sitl"
    (root / "bin").mkdir(parents=True)
    (root / "start").write_text(START)
    (root / "stop").write_text(STOP)
    (root / "bin" / "px4").write_text("")
    return root


def test_unavailable_says_why_and_names_the_variable(tmp_path, fake_root):
    assert "NRD_PX4_SITL is not set" in px4_sitl_unavailable({})
    why = px4_sitl_unavailable({"NRD_PX4_SITL": str(tmp_path / "nowhere")})
    assert "NRD_PX4_SITL=" in why and "start" in why and "missing" in why
    assert px4_sitl_unavailable({"NRD_PX4_SITL": str(fake_root)}) is None
    with pytest.raises(Px4SitlError, match="NRD_PX4_SITL"):
        px4_sitl_root({})


def test_bad_parameter_names_are_refused(fake_root, tmp_path):
    with pytest.raises(Px4SitlError, match="not a PX4 parameter name"):
        Px4Sitl(run_dir=tmp_path / "r", params={"sih_mass; rm -rf": 1.0}, root=fake_root)


def test_instances_are_allocated_apart_and_parameters_reach_the_environment(fake_root, tmp_path):
    a = Px4Sitl(run_dir=tmp_path / "a", params={"SIH_MASS": 1.15, "MC_ROLLRATE_K": 0.6, "SIH_KDV": 3},
                root=fake_root).start()
    b = Px4Sitl(run_dir=tmp_path / "b", root=fake_root).start()
    try:
        assert a.instance != b.instance and a.alive() and b.alive()
        assert a.connect == f"udpin:127.0.0.1:{14540 + a.instance}" and a.system_id == a.instance + 1
        assert (tmp_path / "a" / "params").read_text().split() == ["PX4_PARAM_MC_ROLLRATE_K=0.6",
                                                                     "PX4_PARAM_SIH_KDV=3", "PX4_PARAM_SIH_MASS=1.15"]
        assert f"--instance {a.instance}" in (tmp_path / "a" / "args").read_text()
        with pytest.raises(Px4SitlError, match="taken"):
            Px4Sitl(run_dir=tmp_path / "c", instance=a.instance, root=fake_root).start()
        assert a.wait_ready(1.0) >= 0.0
    finally:
        a.stop()
        b.stop()
    assert not a.alive() and a.pid is None
    again = Px4Sitl(run_dir=tmp_path / "d", instance=a.instance, root=fake_root).start()  # released on stop
    again.stop()


def test_pty_bridge_passes_bytes_both_ways(tmp_path):
    with PtyBridge(tmp_path / "ttyA", tmp_path / "ttyB") as bridge:
        fa = os.open(bridge.path_a, os.O_RDWR | os.O_NOCTTY)
        fb = os.open(bridge.path_b, os.O_RDWR | os.O_NOCTTY)
        try:
            payload = bytes(range(256)) * 40  # raw: every byte value, no line discipline
            os.write(fa, payload)
            got = b""
            deadline = time.monotonic() + 5
            while len(got) < len(payload) and time.monotonic() < deadline:
                if select.select([fb], [], [], 0.5)[0]:
                    got += os.read(fb, 65536)
            assert got == payload
            os.write(fb, b"\xfd\x09back")
            r, _, _ = select.select([fa], [], [], 5)
            assert r and os.read(fa, 64) == b"\xfd\x09back"
            assert bridge.bytes_a_to_b == len(payload)
        finally:
            os.close(fa)
            os.close(fb)
    assert not (tmp_path / "ttyA").exists()
