"""MAVLink 2 signing for nrd, nrd kill and sitl_mock (issue #14: the codec could sign, nothing could enable it)."""

from __future__ import annotations

import dataclasses
import os
import stat

import pytest

from nrd.app.config import load_app_config
from nrd.app.runner import run_sim
from nrd.cli import main
from nrd.core.config import ConfigError
from nrd.link.codec import MavCodec, signing_timestamp_from_unix
from nrd.link.signing import SigningKeyError, TimestampStore, load_key, write_new_key
from nrd.trajectories import make_trajectory

CFG = load_app_config(None)


def _signed(cfg, key_file):
    return dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, signing_key_file=str(key_file)))


def test_keygen_writes_a_private_key_and_refuses_to_overwrite(tmp_path, capsys):
    k = tmp_path / "nrd.key"
    assert main(["keygen", "--out", str(k)]) == 0
    assert stat.S_IMODE(k.stat().st_mode) == 0o600 and len(load_key(k)) == 32
    assert "SETUP_SIGNING" in capsys.readouterr().out
    first = load_key(k)
    assert main(["keygen", "--out", str(k)]) == 2 and "exists" in capsys.readouterr().err
    assert load_key(k) == first
    assert main(["keygen", "--out", str(k), "--force"]) == 0 and load_key(k) != first


def test_a_key_others_can_read_or_a_bad_key_is_refused_naming_the_fix(tmp_path):
    k = tmp_path / "k"
    write_new_key(k)
    os.chmod(k, 0o644)
    with pytest.raises(SigningKeyError, match=r"readable by others \(mode 0644\).*chmod 600"):
        load_key(k)
    os.chmod(k, 0o600)
    k.write_text("not hex\n")
    with pytest.raises(SigningKeyError, match="expected 64 hex digits"):
        load_key(k)
    with pytest.raises(SigningKeyError, match="nrd keygen --out"):
        load_key(tmp_path / "missing")
    bad = tmp_path / "sim.yaml"
    bad.write_text(open("configs/sim.yaml", encoding="utf-8").read().replace(
        "  signing_key_file: null ", f"  signing_key_file: {k} "))
    with pytest.raises(ConfigError, match="link.signing_key_file"):
        load_app_config(str(bad))


def test_the_timestamp_never_goes_back_across_restarts(tmp_path):
    k = tmp_path / "k"
    write_new_key(k)
    wall = [1.7e9]
    store = TimestampStore(k, clock=lambda: wall[0])
    t0 = store.start()
    assert t0 == signing_timestamp_from_unix(1.7e9)
    store.save(t0 + 5000)
    wall[0] = 1.0  # a Raspberry Pi booted without a clock: 1970
    assert TimestampStore(k, clock=lambda: wall[0]).start() == t0 + 5000 + 100_000  # stored + 1 s
    store.save(t0)  # never lowers what is stored
    assert store.stored() == t0 + 5000


def test_a_signed_lockstep_flight_completes_and_every_frame_is_signed(tmp_path):
    k = tmp_path / "k"
    write_new_key(k)
    s = run_sim(_signed(CFG, k), make_trajectory("hover"), duration_s=3.0, run_root=tmp_path)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], s["abort_reason"]
    assert s["link"]["unsigned_rejected"] == 0 and s["link"]["bad_signature"] == 0
    assert TimestampStore(k).stored() > signing_timestamp_from_unix(1.7e9)  # written back


def test_with_the_wrong_key_nothing_gets_through(tmp_path):
    from sitl_mock.lockstep import Lockstep
    from sitl_mock.sim import SitlMock

    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    write_new_key(ours)
    write_new_key(theirs)
    ts = signing_timestamp_from_unix(1.7e9)
    bench = Lockstep(SitlMock("x500v2_paper", None, signing_key=load_key(theirs), signing_timestamp=ts))
    rx = MavCodec(1, 191, signing_key=load_key(ours), signing_timestamp=ts)
    unsigned = MavCodec(1, 191)  # nor does an unsigned companion get anything in
    got = []
    for k in range(1, 200):
        t = k * 0.01
        bench.companion_send(unsigned.pack("HEARTBEAT", type=18, autopilot=8, base_mode=0, custom_mode=0,
                                           system_status=4, mavlink_version=3), t)
        bench.run_until(t)
        for _, data in bench.companion_receive(t):
            got += rx.feed(data, datagram=True)
    assert got == [] and rx.counters.bad_signature > 0
    assert bench.mock.codec.counters.unsigned_rejected > 0


def test_a_timestamp_write_that_fails_never_raises_and_keeps_the_older_one(tmp_path, monkeypatch, capsys):
    """#25 row 9 on a signed link: a full disk (EFBIG/ENOSPC) at the timestamp's write ended nrd with a bare
    '[Errno 27] File too large'; now the write says False, removes its partial file, and the runner warns once."""
    import errno

    from nrd.app import runner

    key = tmp_path / "k.key"
    write_new_key(key)
    store = TimestampStore(key, clock=lambda: 1.7e9)
    assert store.save(1000) and store.stored() == 1000
    real_replace = os.replace

    def full(*a, **k):
        raise OSError(errno.EFBIG, "File too large")

    monkeypatch.setattr(os, "replace", full)
    assert store.save(2000) is False and store.failures == 1 and "File too large" in store.last_error
    assert store.stored() == 1000  # the older value stays
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.key", "k.key.timestamp"]  # no partial file left
    fresh = TimestampStore(key, clock=lambda: 1.7e9)  # the runner warns at a store's first failure
    codec = MavCodec(1, 191, signing_key=load_key(key), signing_timestamp=fresh.start())
    codec.timestamp_store = fresh
    runner.save_signing(codec)
    runner.save_signing(codec)
    err = capsys.readouterr().err
    assert err.count("signing timestamp could not be saved") == 1 and "signing goes on" in err
    monkeypatch.setattr(os, "replace", real_replace)
    assert store.save(3000) and store.stored() == 3000  # the disk takes writes again
