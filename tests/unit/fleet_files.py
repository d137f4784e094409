"""Fleet files for the fleet tests: a shipped one edited (a vehicle's scenario, its overrides, the separation limits)
and written under the test's tmp_path, every vehicle's config an absolute path."""

from __future__ import annotations

from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
FLEETS = REPO / "configs" / "fleets"


def fleet_file(tmp_path: Path, base: str = "circle3", *, name: str | None = None, vehicles: dict | None = None,
               **top) -> Path:
    """configs/fleets/BASE.yaml with top-level keys replaced and ``vehicles`` {name: {key: value}} merged into those
    vehicles; written to tmp_path / NAME.yaml."""
    data = yaml.safe_load((FLEETS / f"{base}.yaml").read_text())
    data.update(top)
    if name is not None:
        data["name"] = name
    for v in data["vehicles"]:
        cfg = v.get("config", "sim")
        if not cfg.endswith(".yaml"):
            v["config"] = str(REPO / "configs" / f"{cfg}.yaml")
        v.update((vehicles or {}).get(v["name"], {}))
    path = tmp_path / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def push_scenario(tmp_path: Path, dv_mps, t_s: float = 18.0) -> str:
    """A sitl_mock scenario file: one push of ``dv_mps`` (m/s, NED) on the true body at ``t_s`` after boot."""
    path = tmp_path / "push.yaml"
    path.write_text(yaml.safe_dump({
        "name": "push_test", "description": "a push on the true body", "expects": "the guard reacts",
        "outcome": "guard", "events": [{"t_s": t_s, "kind": "push", "dv_mps": list(dv_mps), "duration_s": 0.1}]}))
    return str(path)
