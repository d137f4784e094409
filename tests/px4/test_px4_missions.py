"""Full missions on real PX4 firmware (PX4 SITL, SIH quadrotor X, configs/sih.yaml): the daemon over UDP and over a
serial pty, each controller, a perturbed vehicle. Bounds are what a correct mission must show on any machine
(completed, landed, disarmed by PX4's own commander; tracking within a band measured on PX4 with a wide margin), not
benchmark figures (`nrd bench px4` measures those)."""

from __future__ import annotations

from .conftest import fly_summary


def _completed(s: dict) -> None:
    assert s["outcome"] == "completed", s.get("abort_reason")
    assert s["landed"] and s["disarmed"]
    assert not [e for e in s["guard_events"] if e["kind"] in ("command_gap", "low_rate")]


def test_nr_mission_over_udp(px4_sitl, tmp_path):
    px4 = px4_sitl()
    s = fly_summary(px4, tmp_path, "--traj", "lemniscate", "--controller", "nr", "--duration", "8")
    _completed(s)
    assert s["rmse_m"] is not None and s["rmse_m"] < 0.4
