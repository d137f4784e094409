"""``nrd fleet``'s bad inputs: one ``nrd: error:`` line (or its own usage), exit 2, nothing flown, no traceback."""

from __future__ import annotations

import pytest

from nrd.cli import main


def test_fleet_alone_prints_its_own_usage(capsys):
    assert main(["fleet"]) == 2
    err = capsys.readouterr().err
    assert "usage: nrd fleet" in err and "fly|sim|plan" in err


@pytest.mark.parametrize("args, words", [
    (["fleet", "sim", "--fleet", "circle3", "--rerun", "bogus"], "--rerun mode 'bogus'"),
    (["fleet", "sim", "--fleet", "circle3", "--traj", "nope"], "unknown trajectory 'nope'"),
    (["fleet", "plan", "--fleet", "no_such_fleet"], "file not found"),
    (["fleet", "sim", "--fleet", "circle3_mocap"], "flies on PX4's pose"),
])
def test_bad_fleet_flags_are_one_error_line(args, words, capsys, tmp_path):
    assert main(args + ([] if args[1] == "plan" else ["--log-root", str(tmp_path / "runs")])) == 2
    err = capsys.readouterr().err
    assert err.startswith("nrd: error:") and words in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists()


def test_a_control_socket_path_that_is_not_a_socket_is_refused_before_any_link(capsys, tmp_path):
    taken = tmp_path / "notes.txt"
    taken.write_text("keep me")
    assert main(["fleet", "fly", "--fleet", "circle3", "--socket", str(taken), "--log-root",
                 str(tmp_path / "runs"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "is not a socket" in err and "Traceback" not in err
    assert taken.read_text() == "keep me"
    assert not (tmp_path / "runs").exists()  # refused before any file was made
