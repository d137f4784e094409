"""Messages from systems other than the pinned autopilot: counted by (system, component, message), and reported
into events.jsonl at a bounded rate.  Pure.

A foreign sender is never obeyed (the state cache uses only its target's messages), but it is evidence: a second
autopilot, a GCS, a spoofer or a fuzzer on the link.  Each (sender, message) key is reported the first time it is
seen and then at most once per :data:`REPORT_EVERY_S` while its count grows; at most :data:`MAX_KEYS` keys are
kept (the rest are counted under one overflow key), so a flood of forged sender ids costs bounded memory and
bounded log lines.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["MAX_KEYS", "OVERFLOW_KEY", "REPORT_EVERY_S", "ForeignTraffic"]

MAX_KEYS = 64
REPORT_EVERY_S = 10.0
OVERFLOW_KEY = "other senders"


@dataclass
class ForeignTraffic:
    counts: dict = field(default_factory=dict)  # key -> messages
    _reported: dict = field(default_factory=dict)  # key -> (t, count) of the last report
    total: int = 0

    def count(self, system: int, component: int, kind: str) -> None:
        """One message from ``system``/``component`` that is not the target's."""
        self.total += 1
        key = f"{int(system)}/{int(component)} {kind}"
        if key not in self.counts and len(self.counts) >= MAX_KEYS:
            key = OVERFLOW_KEY
        self.counts[key] = self.counts.get(key, 0) + 1

    def drain(self, t: float) -> list[tuple[str, int, int]]:
        """(key, messages so far, new since the last report) to report now (module docstring)."""
        out = []
        for key, n in self.counts.items():
            last = self._reported.get(key)
            if last is None or (n > last[1] and t - last[0] >= REPORT_EVERY_S):
                out.append((key, n, n - (last[1] if last is not None else 0)))
                self._reported[key] = (t, n)
        return out
