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


def test_200_simultaneous_clients_are_all_answered(tmp_path):
    """#25 row 14: 200 `nrd ctl status` at once against a live server on a busy loop (each answer costs 2 ms of
    the loop, as a status of a flying service does): none fails with EAGAIN ("Resource temporarily unavailable")."""
    import threading
    import time

    n = 200
    path = tmp_path / "ctl.sock"

    def handler(req):
        time.sleep(0.002)  # the service's loop is busy: the listen queue fills while it answers
        return {"ok": True, "cmd": req.cmd}

    async def main():
        server = ControlServer(path, handler)
        await server.start()
        barrier = threading.Barrier(n)
        results: list = [None] * n

        def client(i):
            barrier.wait()
            try:
                results[i] = ctl_request(path, {"cmd": "status"}, timeout_s=10.0)
            except OSError as exc:
                results[i] = exc

        threads = [threading.Thread(target=client, args=(i,)) for i in range(n)]
        for th in threads:
            th.start()
        await asyncio.to_thread(lambda: [th.join(30) for th in threads])
        await server.close()
        return results

    results = asyncio.run(main())
    failed = [r for r in results if r != {"ok": True, "cmd": "status"}]
    assert not failed, f"{len(failed)} of {n} failed, e.g. {failed[:3]}"


def test_a_full_listen_queue_is_retried_until_the_timeout_then_named_busy(tmp_path):
    """EAGAIN on connect (the queue full) is waited out with the bounded backoff; past the timeout the error says
    busy, not "no nrd serve answers"."""
    import socket
    import threading
    import time

    path = tmp_path / "q.sock"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(str(path))
    srv.listen(0)
    fillers = []
    for _ in range(8):  # fill the queue: later connects get EAGAIN
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.setblocking(False)
        try:
            c.connect(str(path))
        except BlockingIOError:
            c.close()
            break
        fillers.append(c)
    t0 = time.monotonic()
    with pytest.raises(ControlUnavailable, match="busy"):
        ctl_request(path, {"cmd": "status"}, timeout_s=0.3)
    assert 0.25 <= time.monotonic() - t0 < 1.0

    def serve_later():
        time.sleep(0.2)
        for _ in range(len(fillers) + 1):
            conn, _ = srv.accept()
            conn.recv(4096)
            conn.sendall(b'{"ok": true}\n')
            conn.close()

    th = threading.Thread(target=serve_later, daemon=True)
    th.start()
    for c in fillers:
        c.sendall(b'{"cmd": "status"}\n')
    assert ctl_request(path, {"cmd": "status"}, timeout_s=5.0) == {"ok": True}
    th.join(5)
    for c in fillers:
        c.close()
    srv.close()
