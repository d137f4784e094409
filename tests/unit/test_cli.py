"""The nrd command line: outputs parse, bad input gives one clear line and exit 2."""

import json

import pytest

from nrd.cli import main


def test_bench_controller_json(capsys):
    assert main(["bench", "controller", "--json", "--iterations", "300"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("linear_step_us", "nonlinear_step_us"):
        assert set(out[key]) >= {"median", "p99"}
        assert 0.0 < out[key]["median"] <= out[key]["p99"]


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
        (["trajectories", "--period", "-1"], "must be a positive finite number"),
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
