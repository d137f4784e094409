"""Short real-time flights for the tests whose subject is not the mission's phase lengths or PX4's boot.

A default ``nrd fly`` on the embedded sitl_mock spends ~26 s outside its tracking: PX4's boot to STANDBY (4.5 s,
recording section 1), the 4 s take-off, 2 s settle, 4 s return, then the landing (PX4's own, evidence held over
time, issue #25).  A test about signing, a full disk, a fleet's coordinator or nrd serve's control socket learns
nothing more from those seconds, and the real-time groups fly them one after another (tests/conftest.py): the
suite's 15 minutes on 2 cores (issue #27) are spent there.  These helpers keep every check and shorten only:

* :data:`QUICK_BOOT`: the mock's PX4 reaches STANDBY 0.5 s after it starts (a PX4 that has been up a while, as a
  companion started after the autopilot finds it; commander ``boot_standby_s``);
* :data:`SHORT_MISSION`: take-off 2 s, settle 0.5 s, return 2 s (the landing and its evidence unchanged), the RMSE
  after 1 s of tracking.  A test with an RMSE bound passes ``mission=`` with the default ``transient_s`` back.

The tests of the defaults themselves (tests/e2e/test_fly.py's README flight, the SIGTERM path) keep them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

REPO = Path(__file__).resolve().parents[2]
#: the mock's PX4 already booted (sitl_mock.commander CommanderParams.boot_standby_s: 4.5 s as recorded)
QUICK_BOOT = "name: quick\ncommander: {boot_standby_s: 0.5}\n"
#: mission phases of a short flight (nrd.app.config.MissionConfig keys); the landing is PX4's, unchanged
SHORT_MISSION = {"takeoff_duration_s": 2.0, "settle_s": 0.5, "return_duration_s": 2.0, "transient_s": 1.0}
#: a fleet's short flight keeps the shipped take-off and return: its plan and its separation guard are of those
#: (with the 2 s take-off, on a loaded 2-core machine, the mocap fleet's guard predicted alpha and bravo 0.30 m apart
#: 0.8 s ahead, its 0.3 m bound, and landed the fleet)
FLEET_MISSION = {"takeoff_duration_s": 4.0, "return_duration_s": 4.0}


def quick_boot_scenario(tmp_path: Path) -> Path:
    """A scenario YAML (for ``--scenario`` / ``sim.scenario``) whose PX4 is in STANDBY 0.5 s after the start."""
    path = tmp_path / "quick_boot.yaml"
    path.write_text(QUICK_BOOT, encoding="utf-8")
    return path


def short_config(tmp_path: Path, replace: tuple = (), *, base: str = "sim", mission: Optional[dict] = None,
                 quick_boot: bool = True, name: str = "short.yaml") -> Path:
    """configs/BASE.yaml with :data:`SHORT_MISSION` (updated with ``mission``), ``replace`` ((old, new) text
    pairs, each asserted present) and, with ``quick_boot``, the embedded mock's ``sim.scenario`` set to
    :func:`quick_boot_scenario` (only a ``null`` scenario is replaced; ``--scenario`` on the command line overrides
    the config's, so a test naming scenarios adds the quick-boot file to its list itself)."""
    text = (REPO / "configs" / f"{base}.yaml").read_text(encoding="utf-8")
    for old, new in replace:
        assert old in text, old
        text = text.replace(old, new)
    keys = {**SHORT_MISSION, **(mission or {})}
    lines = text.splitlines()
    for k, v in keys.items():
        hits = [i for i, line in enumerate(lines) if line.startswith(f"  {k}:")]
        assert len(hits) == 1, f"mission key {k} appears {len(hits)} times in configs/{base}.yaml"
        lines[hits[0]] = f"  {k}: {v}"
    if quick_boot:
        hits = [i for i, line in enumerate(lines) if line.startswith("  scenario: null")]
        if hits:
            assert len(hits) == 1, f"sim.scenario appears {len(hits)} times in configs/{base}.yaml"
            lines[hits[0]] = f"  scenario: {quick_boot_scenario(tmp_path)}"
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
