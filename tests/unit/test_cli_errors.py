"""Issue #25 row 15: every bad flag value, file or address is one error line naming the user's flag (or file), the
value and the fix; exit 2 (nrd.cli's usage-error status, argparse's too), never a traceback.

Before: ``--duration 1e9`` named a ``dt_s`` flag nobody can pass; ``udpin:1.2.3.4:P`` printed "[Errno 99] Cannot
assign requested address"; ``--config DIR`` said "file not found"; a full log root ended the flight as "the
embedded sitl_mock exited (1): exit code 1"; ``--seed -5`` said "expected non-negative integer"; a missing or
non-tty serial device and an unresolvable host name were bare errnos; ``bench soak --duration 1e12`` a traceback.
"""

from __future__ import annotations

import pytest

from nrd.cli import main


def _error_line(capsys) -> str:
    """The one line that says what is wrong (argparse puts its usage lines above it)."""
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1, err
    return lines[0]


def _run(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's usage errors
        return exc.code


@pytest.mark.parametrize("argv,needles", [
    (["fly", "--duration", "1e9"], ["--duration", "1e+09 s", "0.1", "3600"]),
    (["sim", "--duration", "1e9"], ["--duration", "1e+09 s", "0.1", "3600"]),
    (["sim", "--duration", "0.01"], ["--duration", "0.01 s", "0.1", "3600"]),
    (["bench", "sim", "--duration", "1e9", "--quick"], ["--duration", "1e+09 s", "3600"]),
    (["bench", "loop", "--duration", "1e9", "--quick"], ["--duration", "1e+09 s", "3600"]),
    (["bench", "soak", "--duration", "1e12"], ["--duration", "1e+12 s", "3600"]),
    (["sim", "--seed", "-5"], ["--seed", "-5", "0..4294967295"]),
    (["identify", "--lockstep", "--seed", "-1", "--out", "/tmp/never-written.yaml"], ["--seed", "-1"]),
    (["bench", "sim", "--seed", "-1", "--quick"], ["--seed", "-1"]),
    (["bench", "faults", "--seed", "-1", "--quick"], ["--seed", "-1"]),
    (["kill", "--connect", "udpin:127.0.0.1:1", "--timeout", "1e9"], ["--timeout", "1e+09 s", "3600"]),
    (["doctor", "--connect", "udpin:127.0.0.1:1", "--timeout", "1e9"], ["--timeout", "1e+09 s", "3600"]),
    (["trajectories", "--period", "1e300"], ["--period", "1e+300 s", "3600"]),
    (["sim", "--period", "1e12"], ["--period", "1e+12 s", "3600"]),
    (["fly", "--period", "1e12"], ["--period", "1e+12 s", "3600"]),
])
def test_out_of_range_flags_name_the_flag_the_value_and_the_range(argv, needles, capsys):
    assert _run(argv) == 2
    line = _error_line(capsys)
    for needle in needles:
        assert needle in line, line


def test_an_address_of_another_host_is_named_with_the_fix(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("NRD_RUNTIME_DIR", str(tmp_path / "rt"))
    for argv in (["fly", "--connect", "udpin:1.2.3.4:14540", "--log-root", str(tmp_path)],
                 ["kill", "--connect", "udpin:1.2.3.4:14540", "--timeout", "0.2"]):
        assert _run(argv) == 2
        line = _error_line(capsys)
        for needle in ("udpin:1.2.3.4:14540", "1.2.3.4 is not an address of this host", "udpin:0.0.0.0:PORT",
                       "udpin:127.0.0.1:PORT"):
            assert needle in line, line


def test_a_config_directory_is_named_with_its_yaml_files(tmp_path, capsys):
    (tmp_path / "a.yaml").write_text("vehicle: {}\n")
    (tmp_path / "b.yaml").write_text("vehicle: {}\n")
    (tmp_path / "notes.txt").write_text("x")
    assert _run(["sim", "--config", str(tmp_path)]) == 2
    line = _error_line(capsys)
    assert f"{tmp_path}: is a directory" in line and "<top level>" not in line, line
    assert "a.yaml" in line and "b.yaml" in line and "notes.txt" not in line, line
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _run(["fly", "--config", str(empty)]) == 2
    line = _error_line(capsys)
    assert "is a directory" in line and "no .yaml file" in line, line


def test_a_config_that_is_not_a_regular_file_is_named(capsys):
    assert _run(["sim", "--config", "/dev/null"]) == 2
    line = _error_line(capsys)
    assert "/dev/null: is not a regular file" in line and "file not found" not in line, line


@pytest.mark.parametrize("device,needles", [
    ("/dev/nrd-no-such-device", ["/dev/nrd-no-such-device", "no such serial device", "/dev/serial/by-id"]),
    ("/dev/null", ["/dev/null", "not a serial port", "/dev/ttyAMA0:921600"]),
])
def test_a_wrong_serial_device_is_named_with_the_fix(device, needles, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("NRD_RUNTIME_DIR", str(tmp_path / "rt"))
    assert _run(["kill", "--connect", f"{device}:57600", "--timeout", "0.2"]) == 2
    line = _error_line(capsys)
    for needle in needles:
        assert needle in line, line
    assert "[Errno" not in line


def test_a_log_root_that_is_a_file_is_named(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    for argv in (["fly", "--log-root", str(f)], ["sim", "--log-root", str(f)], ["serve", "--log-root", str(f)]):
        assert _run(argv) == 2
        line = _error_line(capsys)
        assert "--log-root" in line and f"{f} exists and is not a directory" in line, line


def test_an_install_root_that_is_a_file_is_named(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert _run(["install-service", "--dry-run", "--root", str(f)]) == 2
    line = _error_line(capsys)
    assert "--root" in line and f"{f} exists and is not a directory" in line and "[Errno" not in line, line
    assert _run(["install-service", "--dry-run", "--config", "/dev/null"]) == 2
    line = _error_line(capsys)
    assert "--config /dev/null is not a regular file" in line, line


def test_a_mock_that_dies_of_a_full_log_root_is_not_blamed(tmp_path):
    """The mock's log could not be written (the log root is full): the error names the log root, ENOSPC and the
    fix, not 'exit code 1'."""
    from nrd.app.runner import mock_exit_text

    text = mock_exit_text([], 1, tmp_path / "run", free_bytes=0)
    for needle in (str(tmp_path), "No space left on device", "ENOSPC", "--log-root", "free space"):
        assert needle in text, text
    assert "sitl_mock" not in text or "not the mock" in text
    assert mock_exit_text(["ValueError: unknown vehicle 'x'"], 1, tmp_path / "run", free_bytes=10**9) == \
        "ValueError: unknown vehicle 'x'"
    assert mock_exit_text([], 1, tmp_path / "run", free_bytes=10**9) == "exit code 1"
    assert "--log-root" in mock_exit_text(["OSError: [Errno 28] No space left on device"], 1, tmp_path / "run",
                                          free_bytes=10**9)


def test_a_control_socket_path_that_is_a_file_is_refused_and_the_file_kept(tmp_path):
    """``nrd serve --socket FILE`` unlinked FILE as a "stale socket" and served there: as root, ``--socket
    /etc/passwd`` deleted /etc/passwd (found probing serve's flags for this row).  Only a socket is replaced."""
    import asyncio

    from nrd.service.control import ControlServer

    f = tmp_path / "precious.txt"
    f.write_text("keep me")

    async def start():
        server = ControlServer(f, lambda request: {})
        try:
            await server.start()
        finally:
            await server.close()

    with pytest.raises(OSError, match="exists and is not a socket") as exc:
        asyncio.run(start())
    assert str(f) in str(exc.value) and "--socket" in str(exc.value)
    assert f.read_text() == "keep me"
