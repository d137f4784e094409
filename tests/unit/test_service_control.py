"""The control socket (nrd.service.control): 0660, a stale socket replaced, a live one never stolen, every client
error a named OSError (the CLI's one ``nrd: error:`` line)."""

from __future__ import annotations

import asyncio
import os
import stat

import pytest

from nrd.service.control import ControlServer, ControlUnavailable, control_socket_path, ctl_request


def _serve_and_ask(path, handler, requests):
    async def main():
        server = ControlServer(path, handler)
        await server.start()
        mode = stat.S_IMODE(os.stat(path).st_mode)
        answers = [await asyncio.to_thread(ctl_request, path, r) for r in requests]
        await server.close()
        return mode, answers

    return asyncio.run(main())


def test_answers_with_mode_0660_and_removes_the_socket_on_close(tmp_path):
    path = tmp_path / "ctl.sock"
    mode, answers = _serve_and_ask(path, lambda req: {"ok": True, "cmd": req.cmd}, [{"cmd": "status"}])
    assert mode == 0o660 and answers == [{"ok": True, "cmd": "status"}]
    assert not path.exists()


def test_a_bad_request_and_a_handler_crash_are_answers(tmp_path):
    def handler(req):
        raise RuntimeError("boom")

    _, answers = _serve_and_ask(tmp_path / "c.sock", handler, [{"cmd": "fly"}, {"cmd": "status"}])
    assert answers[0]["ok"] is False and "unknown cmd 'fly'" in answers[0]["error"]
    assert answers[1]["ok"] is False and "RuntimeError: boom" in answers[1]["error"]


def test_a_stale_socket_file_is_replaced_and_a_live_one_is_refused(tmp_path):
    import socket

    path = tmp_path / "ctl.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(path))  # bound, never listening: what a SIGKILLed service leaves
    s.close()
    _, answers = _serve_and_ask(path, lambda req: {"ok": True}, [{"cmd": "status"}])
    assert answers == [{"ok": True}]

    async def two():
        first = ControlServer(path, lambda req: {"ok": True})
        await first.start()
        try:
            with pytest.raises(OSError, match="another nrd serve answers on"):
                await ControlServer(path, lambda req: {"ok": True}).start()
        finally:
            await first.close()

    asyncio.run(two())


def test_client_errors_name_the_socket_and_the_fix(tmp_path):
    with pytest.raises(ControlUnavailable, match="no nrd serve control socket at .*--instance NAME"):
        ctl_request(tmp_path / "missing.sock", {"cmd": "status"})
    assert issubclass(ControlUnavailable, OSError)


def test_socket_path_rules(tmp_path):
    assert control_socket_path("/x/y.sock", env={}) == __import__("pathlib").Path("/x/y.sock")
    assert str(control_socket_path(None, env={"RUNTIME_DIRECTORY": "/run/nrd/x500"})) == "/run/nrd/x500/ctl.sock"


def test_nrd_ctl_without_a_service_is_one_error_line(tmp_path, capsys):
    from nrd.cli import main

    assert main(["ctl", "--socket", str(tmp_path / "none.sock"), "status"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("nrd: error: no nrd serve control socket at")
