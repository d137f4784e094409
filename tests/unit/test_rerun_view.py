"""rerun view and replay: a recorded hover flight -> .rrd read back with rerun's own API (headless)."""

from __future__ import annotations

import collections
import json
import math

import numpy as np
import pytest

pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from nrd.cli import main  # noqa: E402
from nrd.core.frames import euler_from_quat, quat_from_euler, quat_multiply  # noqa: E402
from nrd.records.replay import body_rates_from_euler, load_flight_log  # noqa: E402
from nrd.viz.rerun_view import ENTITY_PATHS, parse_rerun_args  # noqa: E402


def _rows_per_entity(path) -> dict:
    """Non-static rows per entity path, from the .rrd's chunk manifest (rerun.chunk.RrdReader)."""
    rows = collections.Counter()
    for line in RrdReader(str(path)).store().summary().splitlines():
        parts = line.split()
        if "static=False" in parts:
            rows[parts[0]] += int(line.split("rows=")[1].split()[0])
        else:
            rows.setdefault(parts[0], 0)
    return dict(rows)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    root = tmp_path_factory.mktemp("runs")
    summary = run_sim(load_app_config(None), make_trajectory("hover"), duration_s=3.0, run_root=root)
    return summary


def test_replay_save_contains_entities_and_samples(flight, tmp_path):
    out = tmp_path / "x.rrd"
    assert main(["replay", flight["log_dir"], "--rerun", "save", str(out), "--every", "4"]) == 0
    rows = _rows_per_entity(out)
    for path in ENTITY_PATHS:
        assert path in rows, path
    ticks, events, _ = load_flight_log(flight["log_dir"])
    n_track = sum(1 for r in ticks if r["phase"] == "track")
    assert n_track > 100
    assert rows["/plots/position/x"] >= len(ticks) // 4 >= n_track // 4
    assert rows["/world/vehicle"] >= len(ticks) // 4
    assert rows["/events"] == len(events) + 1  # + the summary line


def test_live_sim_with_rerun_save(tmp_path, capsys):
    out = tmp_path / "live.rrd"
    code = main(["sim", "--traj", "hover", "--duration", "2", "--log-root", str(tmp_path / "runs"),
                 "--rerun", "save", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["viewer_us"]["median"] is not None
    rows = _rows_per_entity(out)
    assert rows["/world/vehicle"] > 50 and rows["/plots/rates/p"] > 50 and rows["/events"] >= 3


@pytest.mark.parametrize("args, msg", [
    (["bogus"], "not one of"), (["save"], "needs a file"), (["save", "x.txt"], "end in .rrd"),
    (["spawn", "x"], "takes no argument"), (["connect", "http://x"], "must start with"),
    (["save", "/nonexistent-dir/x.rrd"], "does not exist"), (["a", "b", "c"], "at most one"),
])
def test_bad_rerun_arguments(args, msg):
    with pytest.raises(ValueError, match=msg):
        parse_rerun_args(args)


def test_cli_bad_rerun_is_one_error_line(tmp_path, capsys):
    assert main(["sim", "--traj", "hover", "--rerun", "save", "x.txt", "--log-root", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nrd: error:") and ".rrd" in err and "Traceback" not in err


def test_bad_and_corrupt_logs(tmp_path, flight, capsys):
    rrd = str(tmp_path / "y.rrd")
    assert main(["replay", str(tmp_path / "missing"), "--rerun", "save", rrd]) == 2
    assert "does not exist" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["replay", str(empty), "--rerun", "save", rrd]) == 2
    assert "no ticks.csv" in capsys.readouterr().err
    import shutil
    bad = tmp_path / "bad"
    shutil.copytree(flight["log_dir"], bad)
    lines = (bad / "ticks.csv").read_text().splitlines()
    (bad / "ticks.csv").write_text("\n".join(lines[:10] + [lines[10][: len(lines[10]) // 2]]) + "\n")
    assert main(["replay", str(bad), "--rerun", "save", rrd]) == 2
    assert "line 11" in capsys.readouterr().err
    (bad / "ticks.csv").write_text("\n".join(lines[:5]) + "\n")
    (bad / "events.jsonl").write_text('{"t": 0.0, "kind": "mode"}\n{not json\n')
    assert main(["replay", str(bad), "--rerun", "save", rrd]) == 2
    assert "events.jsonl line 2" in capsys.readouterr().err


def test_body_rates_from_euler_constant_rate():
    """A constant body rate w integrated exactly (q' = q (x) exp(w dt/2)) is recovered from the Euler angles."""
    w = np.array([0.3, -0.2, 0.5])
    dt = 0.01
    n = 200
    q = quat_from_euler(0.1, -0.05, 3.0)
    ang = np.linalg.norm(w) * dt
    dq = np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * w / np.linalg.norm(w)])
    eul = []
    for _ in range(n):
        eul.append(euler_from_quat(q))
        q = quat_multiply(q, dq)
    eul = np.array(eul)
    rates = body_rates_from_euler(np.arange(n) * dt, eul[:, 0], eul[:, 1], eul[:, 2])
    assert np.all(np.isnan(rates[[0, -1]]))
    np.testing.assert_allclose(rates[1:-1], np.tile(w, (n - 2, 1)), atol=2e-4)
