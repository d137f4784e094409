"""Impairment model: statistics against binomial / normal / uniform closed forms, FIFO order,
reordering only when enabled, reproducibility, config validation, and drops seen by the codec."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrd.core.config import ConfigError, from_mapping
from nrd.link.codec import MavCodec
from nrd.link.impairment import Impairment, ImpairmentConfig

N = 10_000
DT = 0.1  # 10 Hz: >> jitter, so the FIFO never binds in the latency statistics


def _run(cfg: ImpairmentConfig, seed: int = 1, n: int = N, dt: float = DT, frame_of=None):
    imp = Impairment(cfg, np.random.default_rng(seed))
    frame_of = frame_of or (lambda i: i.to_bytes(4, "little") + b"\x55" * 20)
    out = []  # (send index, t_send, t_deliver, bytes)
    for i in range(n):
        t = i * dt
        for t_del, data in imp.schedule(frame_of(i), t):
            out.append((i, t, t_del, data))
    return imp, out


def _within_binomial(k: int, n: int, p: float, sigmas: float = 4.0) -> bool:
    return abs(k - n * p) <= sigmas * math.sqrt(n * p * (1 - p))


def test_identity_by_default_and_draws_nothing():
    imp = Impairment()  # no rng needed
    assert imp.config.is_identity
    assert imp.schedule(b"abc", 1.25) == [(1.25, b"abc")]


def test_non_identity_needs_a_generator():
    with pytest.raises(ValueError, match="Generator"):
        Impairment(ImpairmentConfig(loss=0.1))


@pytest.mark.parametrize("p", [0.01, 0.1, 0.5])
def test_loss_rate_binomial(p):
    imp, out = _run(ImpairmentConfig(loss=p))
    lost = N - len(out)
    assert lost == imp.counters.lost
    assert _within_binomial(lost, N, p)
    assert all(t_del == t for _, t, t_del, _ in out)  # no latency configured


def test_loss_one_and_zero():
    assert _run(ImpairmentConfig(loss=1.0), n=100)[1] == []
    assert len(_run(ImpairmentConfig(loss=0.0, latency_s=0.01), n=100)[1]) == 100


def test_gaussian_latency_mean_and_std():
    lat, jit = 0.05, 0.005  # clipping at 0 is a 10-sigma event
    _, out = _run(ImpairmentConfig(latency_s=lat, jitter_s=jit))
    d = np.array([t_del - t for _, t, t_del, _ in out])
    assert len(d) == N
    assert abs(d.mean() - lat) <= 4 * jit / math.sqrt(N)
    assert abs(d.std(ddof=1) - jit) <= 4 * jit / math.sqrt(2 * (N - 1))


def test_uniform_jitter_bounds_and_std():
    lat, jit = 0.02, 0.01
    _, out = _run(ImpairmentConfig(latency_s=lat, jitter_s=jit, jitter_kind="uniform"))
    d = np.array([t_del - t for _, t, t_del, _ in out])
    assert d.min() >= lat - jit - 1e-12 and d.max() <= lat + jit + 1e-12
    sd = jit / math.sqrt(3)  # std of U(-j, j)
    assert abs(d.mean() - lat) <= 4 * sd / math.sqrt(N)
    # var of the sample variance of a uniform: (mu4 - sigma^4)/n with mu4 = j^4/5
    se_var = math.sqrt((jit**4 / 5 - sd**4) / N)
    assert abs(d.var(ddof=1) - sd**2) <= 4 * se_var


def test_delay_clipped_at_zero_half_normal_mean():
    """latency 0, jitter s: delay = max(0, s Z), mean s / sqrt(2 pi) (closed form)."""
    s = 0.01
    _, out = _run(ImpairmentConfig(jitter_s=s))
    d = np.array([t_del - t for _, t, t_del, _ in out])
    assert d.min() >= 0.0
    assert abs((d == 0).mean() - 0.5) <= 4 * math.sqrt(0.25 / N)
    sd_half = s * math.sqrt(0.5 - 1 / (2 * math.pi))  # std of max(0, sZ)
    assert abs(d.mean() - s / math.sqrt(2 * math.pi)) <= 4 * sd_half / math.sqrt(N)


def test_jitter_never_reorders_without_reorder():
    # jitter 5x the spacing: independent delays would reorder constantly; the FIFO does not
    imp, out = _run(ImpairmentConfig(latency_s=0.02, jitter_s=0.05), dt=0.01)
    idx = [i for i, *_ in out]
    times = [t_del for _, _, t_del, _ in out]
    assert idx == sorted(idx)
    assert all(a <= b for a, b in zip(times, times[1:]))
    assert all(t_del >= t for _, t, t_del, _ in out)
    assert imp.counters.reordered == 0


def test_reordering_only_when_enabled():
    window = 0.05
    imp, out = _run(ImpairmentConfig(latency_s=0.01, reorder=0.1, reorder_window_s=window), dt=0.01)
    assert _within_binomial(imp.counters.reordered, N, 0.1)
    by_time = [i for i, _, _, _ in sorted(out, key=lambda x: x[2])]
    inversions = sum(1 for a, b in zip(by_time, by_time[1:]) if a > b)
    assert inversions > 0
    extra = [t_del - t - 0.01 for _, t, t_del, _ in out]
    assert min(extra) >= -1e-12 and max(extra) <= window + 1e-12
    # frames that were not held back keep their order and nominal latency
    held = sum(1 for e in extra if e > 1e-12)
    assert held <= imp.counters.reordered


def test_duplicates():
    p = 0.05
    imp, out = _run(ImpairmentConfig(duplicate=p, latency_s=0.01, jitter_s=0.002))
    counts = np.bincount([i for i, *_ in out], minlength=N)
    dups = int((counts == 2).sum())
    assert set(np.unique(counts)) <= {1, 2}
    assert dups == imp.counters.duplicated
    assert _within_binomial(dups, N, p)
    first = {}
    for i, _, t_del, data in out:
        if i in first:
            assert data == first[i][1] and t_del >= first[i][0]
        else:
            first[i] = (t_del, data)


def test_garbage_prefix():
    p, max_len = 0.2, 8
    imp, out = _run(ImpairmentConfig(garbage=p, garbage_max_bytes=max_len))
    frame_len = 24
    extra = [len(data) - frame_len for _, _, _, data in out]
    n_garbage = sum(1 for e in extra if e > 0)
    assert n_garbage == imp.counters.garbage_frames and sum(extra) == imp.counters.garbage_bytes
    assert max(extra) <= max_len and min(extra) >= 0
    assert _within_binomial(n_garbage, N, p)
    assert abs(np.mean([e for e in extra if e > 0]) - (max_len + 1) / 2) < 0.2  # U{1..8}, se ~ 0.05
    for i, _, _, data in out:
        assert data.endswith(i.to_bytes(4, "little") + b"\x55" * 20)


def test_corruption_flips_exactly_one_byte():
    imp, out = _run(ImpairmentConfig(corrupt=0.3), n=2000)
    n_bad = 0
    for i, _, _, data in out:
        ref = i.to_bytes(4, "little") + b"\x55" * 20
        diff = sum(1 for a, b in zip(ref, data) if a != b)
        assert diff in (0, 1) and len(data) == len(ref)
        n_bad += diff
    assert n_bad == imp.counters.corrupted
    assert _within_binomial(n_bad, 2000, 0.3)


ALL = ImpairmentConfig(latency_s=0.01, jitter_s=0.003, loss=0.05, duplicate=0.02, reorder=0.02,
                       reorder_window_s=0.03, garbage=0.05, corrupt=0.01)


def test_reproducible_per_seed():
    a = _run(ALL, seed=7, n=2000, dt=0.01)[1]
    b = _run(ALL, seed=7, n=2000, dt=0.01)[1]
    c = _run(ALL, seed=8, n=2000, dt=0.01)[1]
    assert a == b
    assert a != c


def test_common_random_numbers_across_loss_settings():
    """Changing the loss probability keeps every surviving frame's delay (fixed draws per frame)."""
    base = ImpairmentConfig(latency_s=0.05, jitter_s=0.005)
    _, a = _run(base, n=500)
    _, b = _run(ImpairmentConfig(latency_s=0.05, jitter_s=0.005, loss=0.3), n=500)
    delays_a = {i: t_del for i, _, t_del, _ in a}
    assert all(delays_a[i] == t_del for i, _, t_del, _ in b)


def test_loss_seen_by_codec_as_drops():
    """Frames lost by the channel are exactly the codec's sequence-gap drops (runs << 224),
    except losses after the last delivered frame, which no later sequence number reveals."""
    cfg = ImpairmentConfig(loss=0.05, latency_s=0.005, jitter_s=0.001)
    imp = Impairment(cfg, np.random.default_rng(3))
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    arrivals = []
    n = 3000
    for i in range(n):
        frame = tx.pack("ATTITUDE_QUATERNION", time_boot_ms=i, q1=1, q2=0, q3=0, q4=0, rollspeed=0, pitchspeed=0, yawspeed=0)
        arrivals += imp.schedule(frame, i * 0.01)
    got = []
    for _, data in sorted(arrivals, key=lambda x: x[0]):
        got += [m.time_boot_ms for m in rx.feed(data)]
    lost = sorted(set(range(n)) - set(got))
    assert len(lost) == imp.counters.lost > 0
    trailing = sum(1 for i in lost if i > max(got))
    assert rx.counters.dropped == len(lost) - trailing
    assert got == sorted(got)  # FIFO: no reordering


# ------------------------------------------------------------------ config
def test_config_from_mapping_and_errors():
    cfg = from_mapping(ImpairmentConfig, {"latency_s": 0.02, "loss": 0.01, "jitter_kind": "uniform"}, source="link.yaml", prefix="link.a_to_b")
    assert cfg.latency_s == 0.02 and cfg.jitter_kind == "uniform"
    with pytest.raises(ConfigError, match=r"link.yaml: link.a_to_b.loss: 1.5 is out of range"):
        from_mapping(ImpairmentConfig, {"loss": 1.5}, source="link.yaml", prefix="link.a_to_b")
    with pytest.raises(ConfigError, match="unknown key"):
        from_mapping(ImpairmentConfig, {"lossy": 0.1})
    with pytest.raises(ConfigError, match="choose one of"):
        from_mapping(ImpairmentConfig, {"jitter_kind": "pareto"})
    with pytest.raises(ConfigError, match="reorder_window_s"):
        from_mapping(ImpairmentConfig, {"reorder": 0.1}, source="link.yaml")
    with pytest.raises(ConfigError, match="ImpairmentConfig.latency_s"):
        ImpairmentConfig(latency_s=-1.0)
    with pytest.raises(ConfigError, match="garbage_max_bytes"):
        ImpairmentConfig(garbage_max_bytes=0)
