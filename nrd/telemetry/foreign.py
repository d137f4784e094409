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


#: at most this many (address, system, component) claims are kept by an AutopilotRoster
MAX_ROSTER = 16
#: a dropped datagram of an address is looked at (for the roster) at most once per this many seconds
PEEK_EVERY_S = 0.5


@dataclass
class AutopilotRoster:
    """Who claimed to be an autopilot on the link (issue #25 row 11): HEARTBEATs of an autopilot type (not a GCS,
    not a companion), keyed by (address, system, component), counted, bounded (:data:`MAX_ROSTER`).  Fed by the shell
    from delivered datagrams and, at most every :data:`PEEK_EVERY_S` per address, from the datagrams the udpin pin
    dropped (:meth:`wants_peek`), so a refusal can name every autopilot heard.  Pure."""

    heartbeats: dict = field(default_factory=dict)  # (address, system, component) -> HEARTBEATs
    _peeked: dict = field(default_factory=dict)  # address -> t of the last look at a dropped datagram

    def heard(self, address, system: int, component: int) -> None:
        key = (address, int(system), int(component))
        if key in self.heartbeats or len(self.heartbeats) < MAX_ROSTER:
            self.heartbeats[key] = self.heartbeats.get(key, 0) + 1

    def wants_peek(self, address, t: float) -> bool:
        """Look at this dropped datagram of ``address`` (rate and count bounded: a flood costs nothing more)?"""
        last = self._peeked.get(address)
        if (last is None and len(self._peeked) >= MAX_ROSTER) or (last is not None and t - last < PEEK_EVERY_S):
            return False
        self._peeked[address] = t
        return True


def _addr(a) -> str:
    return f"{a[0]}:{a[1]}" if isinstance(a, tuple) and len(a) == 2 else str(a)


def link_refusal_note(target, peer, roster: dict, unsigned_by_system: dict, bad_signature_by_system: dict,
                      pinned_system) -> str | None:
    """What to add to a refusal before take-off (no HEARTBEAT, no pose...) about who was heard on the link, or None.

    * No target, frames refused for want of a valid signature (issue #25 row 12): "heard N unsigned frames from
      system S: the autopilot does not sign (or uses another key)", and for badly signed ones "signed with another
      key", with the fix.
    * Several autopilots (system, component or address) heard (row 11): each named, the target marked, and the fix
      ``link.target_system: N`` for every other system id (the same id at two addresses: stop the other sender).
    ``roster`` is :attr:`AutopilotRoster.heartbeats`; ``target`` (system, component) or None; ``peer`` its address.
    """
    parts = []
    if target is None:
        for sysid, n in sorted(unsigned_by_system.items(), key=lambda kv: -kv[1]):
            who = f"system {sysid}" if sysid >= 0 else "other systems"
            parts.append(f"heard {n} unsigned frames from {who}: the autopilot does not sign (or uses another key); "
                         "give it nrd's key (README: MAVLink 2 signing) or set link.signing_key_file: null")
        for sysid, n in sorted(bad_signature_by_system.items(), key=lambda kv: -kv[1]):
            who = f"system {sysid}" if sysid >= 0 else "other systems"
            parts.append(f"heard {n} frames from {who} signed with another key (or replayed): give the autopilot "
                         "nrd's key (link.signing_key_file)")
    claims = sorted(roster.items(), key=lambda kv: (str(kv[0][0]), kv[0][1], kv[0][2]))
    if len(claims) > 1 or (claims and target is not None and (claims[0][0][1], claims[0][0][2]) != tuple(target)):
        named = []
        for (address, sysid, compid), n in claims:
            mark = " (the target)" if target is not None and (sysid, compid) == tuple(target) and (
                peer is None or address == peer) else ""
            named.append(f"system {sysid} component {compid} at {_addr(address)}{mark}, {n} HEARTBEATs")
        others = sorted({s for (_a, s, _c), _n in claims if target is None or s != target[0]})
        if pinned_system is None and others:
            fix = " or ".join(f"link.target_system: {s}" for s in others)
            how = f"if the vehicle is not system {target[0]}, set {fix}" if target is not None else f"set {fix}"
        else:
            how = "stop the other sender, or pin the autopilot with link.target_system"
        same = [s for s in {s for (_a, s, _c) in roster} if len({a for (a, s2, _c) in roster if s2 == s}) > 1]
        if same:
            how += f"; system {same[0]} is claimed from more than one address: stop the sender that is not the vehicle"
        parts.append(f"autopilots heard: {'; '.join(named)}; {how}")
    return "; ".join(parts) or None
