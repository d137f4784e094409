"""The nrd command line: outputs parse, bad input gives one clear line and exit 2."""

import json

import pytest

from nrd.cli import main


def test_bench_controller_json(capsys):
    assert main(["bench", "controller", "--json", "--iterations", "300"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("linear_step_us", "nonlinear_step_us", "nr_plus_step_us", "nr_plus_tracking_step_us",
                "nr_plus_python_step_us"):
        assert set(out[key]) >= {"median", "p99"}
        assert 0.0 < out[key]["median"] <= out[key]["p99"]
    assert out["backend"]["name"] in ("numba", "python") and out["backend"]["reason"]
    rounds = out["rounds"]  # the ratio is the median over interleaved rounds of each round's ratio
    per_round = sorted(p / q for p, q in zip(rounds["nr_plus_median_us"], rounds["linear_median_us"]))
    assert rounds["n"] == len(per_round) == 10
    assert out["ratios"]["nr_plus_over_linear"] == pytest.approx(0.5 * (per_round[4] + per_round[5]), rel=0.01)
    assert per_round[0] <= out["ratios"]["nr_plus_over_linear"] <= per_round[-1]
    assert 0.0 <= out["nr_plus_tracking_ladder_share"] < 0.5  # the tracking row is the base horizon's tick


def test_trajectories_table_and_json(capsys):
    assert main(["trajectories"]) == 0
    text = capsys.readouterr().out
    for name in ("hover", "circle_horizontal", "lemniscate_horizontal (lemniscate)", "lemniscate_vertical_tall", "helix"):
        assert name in text
    assert main(["trajectories", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    circle = next(r for r in rows if r["name"] == "circle_horizontal")
    assert circle["peak_speed_mps"] == pytest.approx(0.8 * 2 * 3.141592653589793 / 3.14, rel=1e-3)


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["trajectories", "--period", "-1"], "-1 s is out of range; allowed: 0.1..3600 s"),
        (["trajectories", "--mass", "abc"], "is not a number"),
        (["bench", "controller", "--iterations", "0"], "positive whole number"),
        (["nosuchcommand"], "invalid choice"),
    ],
)
def test_bad_input_is_one_clear_error(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "usage: nrd" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["sim", "--config", "/nonexistent.yaml"], "file not found"),
        (["sim", "--scenario", "no_such"], "scenario not found"),
        (["sim", "--vehicle", "no_such"], "unknown vehicle"),
        (["fly", "--scenario", "no_such"], "scenario not found"),  # the embedded mock's input: checked before it starts
        (["fly", "--vehicle", "no_such"], "unknown vehicle"),
        (["fly", "--connect", "tcp:1.2.3.4"], "tcp:1.2.3.4"),
        (["sim", "--traj", "circle_horizontal", "--period", "0.5"], "preflight failed"),
    ],
)
def test_bad_mission_inputs_fail_before_flying(argv, needle, capsys, tmp_path):
    code = main([*argv, "--log-root", str(tmp_path)]) if argv[0] in ("sim", "fly") else main(argv)
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err


def test_bad_config_key_names_file_and_key(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text("vehicle: {name: x}\ncontroller: {alpha: [30, 30, 30, -1]}\n")
    assert main(["sim", "--config", str(p), "--log-root", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "controller.alpha[3]" in err


def test_kill_without_daemon_explains(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    assert main(["kill"]) == 2
    assert "no running nrd daemon" in capsys.readouterr().err


def test_the_config_names_the_controller_when_the_command_line_does_not(tmp_path, capsys):
    src = open("configs/sim.yaml", encoding="utf-8").read()
    cfg = tmp_path / "plus.yaml"
    cfg.write_text(src.replace("  controller: nr                 #", "  controller: nr-plus            #"), encoding="utf-8")
    rc = main(["sim", "--config", str(cfg), "--traj", "hover", "--duration", "3", "--json", "--log-root", str(tmp_path)])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and s["controller"] == "nr-plus" and s["outcome"] == "completed"
    rc = main(["sim", "--config", str(cfg), "--controller", "nr", "--traj", "hover", "--duration", "3", "--json",
               "--log-root", str(tmp_path)])
    assert rc == 0 and json.loads(capsys.readouterr().out)["controller"] == "nr"  # the flag wins


def test_bench_identify_prints_the_nr_plus_numbers(capsys):
    assert main(["bench", "identify", "--vehicle", "sih_quadx", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert len(r["actuator_dead_s"]) == 4 and 0.028 <= r["actuator_dead_s"][1] <= 0.040


def test_a_second_daemon_on_a_busy_link_is_one_error_line(tmp_path, monkeypatch, capsys):
    from nrd.app.runtime import DaemonLock

    monkeypatch.setenv("NRD_RUNTIME_DIR", str(tmp_path))
    holder = DaemonLock("udpin:127.0.0.1:14999")
    holder.acquire()
    holder.publish(str(tmp_path / "run"))
    try:
        code = main(["fly", "--connect", "udpin:127.0.0.1:14999", "--traj", "hover", "--duration", "1",
                     "--log-root", str(tmp_path)])
    finally:
        holder.release()
    err = capsys.readouterr().err
    assert code == 2 and "udpin:127.0.0.1:14999 is in use by nrd pid" in err and "Traceback" not in err
    assert not list(tmp_path.glob("*-hover-*"))  # refused before any run directory or socket


def test_exit_codes_say_a_completed_flight_whose_log_degraded():
    """#25 row 9: 3 when the mission completed but its log could not all be written (a script sees the record is
    incomplete); the other codes unchanged."""
    from nrd.cli import _exit_code

    assert _exit_code({"outcome": "completed", "log_degraded": False}) == 0
    assert _exit_code({"outcome": "completed", "log_degraded": True}) == 3
    assert _exit_code({"outcome": "aborted", "log_degraded": True}) == 1
    assert _exit_code({"outcome": "aborted", "refused": ["x"]}) == 2 and _exit_code({}) == 1
