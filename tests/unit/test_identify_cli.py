"""nrd identify's bad inputs (flags, the identify: section) are one clear error line, exit 2, nothing flown."""

from __future__ import annotations

import pytest

from nrd.cli import main


@pytest.mark.parametrize("argv, words", [
    (["--mass", "0"], "--mass: 0 kg is out of range; allowed: 0.05..100 kg"),
    (["--mass", "x"], "--mass: 'x' is not a number"),
])
def test_bad_flags_are_named(tmp_path, capsys, argv, words):
    with pytest.raises(SystemExit) as exc:
        main(["identify", "--out", str(tmp_path / "v.yaml"), *argv])
    assert exc.value.code == 2 and words in capsys.readouterr().err


def test_an_existing_out_and_a_missing_directory_are_refused_before_flying(tmp_path, capsys):
    out = tmp_path / "v.yaml"
    out.write_text("keep me")
    assert main(["identify", "--out", str(out)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err and out.read_text() == "keep me"
    assert main(["identify", "--out", str(tmp_path / "nope" / "v.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_mass_and_thrust_known_together_are_refused(tmp_path, capsys):
    assert main(["identify", "--out", str(tmp_path / "v.yaml"), "--mass", "1.7", "--thrust-known",
                 "--lockstep"]) == 2
    assert "give one of --mass" in capsys.readouterr().err and not (tmp_path / "v.yaml").exists()


@pytest.mark.parametrize("section, key, value, words", [
    ("identify", "pulse_s", 5.0, "pulse_s"),
    ("identify", "controller", "nope", "unknown controller 'nope'"),
    ("identify", "bogus", 1, "bogus"),
    ("service", "traj", "nope", "unknown trajectory 'nope'"),
    ("service", "duration_s", -1, "duration_s"),
    ("service", "keep_runs", 0, "keep_runs"),
])
def test_bad_identify_and_service_keys_name_the_key(tmp_path, capsys, section, key, value, words):
    import yaml

    from nrd.app.config import DEFAULT_CONFIG

    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    data[section][key] = value
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(data))
    assert main(["identify", "--config", str(cfg), "--out", str(tmp_path / "v.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("nrd: error: ") and words in err[0] and str(cfg) in err[0]
