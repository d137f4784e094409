"""``nrd bench mocap``: motion-capture poses against PX4's ODOMETRY, measured against sitl_mock's truth (issue #13).

Each cell is one full lockstep mission (:func:`nrd.app.runner.run_sim`) of the lemniscate in the ``realistic``
scenario, flown by ``nr`` and ``nr-plus`` on one pose set-up:

* ``px4``: PX4's ODOMETRY (the estimator stand-in: truth + noise + delay on PX4's 8 ms grid);
* ``natnet-filter`` / ``qtm-filter``: sitl_mock's NatNet / QTM model (120 Hz, 4 ms capture-to-send, the
  protocol's timing information only), relayed to PX4 as vision, velocity from nrd's line-fit filter;
* ``natnet-px4vel``: the same mocap pose, velocity from PX4's EKF (the mock fuses the relayed vision);
* ``*-noisy``: the mocap with 1 mm / 0.3 deg noise (1 sigma) instead of 0.2 mm / 0.06 deg.

The number that counts is ``truth_rmse_m``: the reference at the time the flown pose describes against the TRUE
position then (:mod:`nrd.records.truth`), after the 5 s transient; ``rmse_m`` is the same against the measured
pose.  The latency budget per hop is the summary's ``latency_budget_ms``.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any, Optional

__all__ = ["CELLS", "run_cell", "run_matrix", "add_parser"]

NOISY = "mocap:\n  pos_noise_std_m: 0.001\n  att_noise_std_rad: 0.005\n"

#: key -> (pose.source, pose.velocity, noisy mocap)
CELLS: dict[str, tuple[str, str, bool]] = {
    "px4": ("px4", "filter", False),
    "natnet-filter": ("natnet", "filter", False),
    "natnet-px4vel": ("natnet", "px4", False),
    "qtm-filter": ("qtm", "filter", False),
    "natnet-filter-noisy": ("natnet", "filter", True),
    "natnet-px4vel-noisy": ("natnet", "px4", True),
}
CONTROLLERS = ("nr", "nr-plus")


def run_cell(key: str, controller: str, duration_s: float, seed: int, config: Optional[str] = None) -> dict:
    """One mission; the numbers of the table."""
    import dataclasses

    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    source, velocity, noisy = CELLS[key]
    cfg = load_app_config(config)
    cfg = dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, source=source, velocity=velocity))
    with tempfile.TemporaryDirectory() as tmp:
        scenario = "realistic"
        if noisy:
            path = Path(tmp) / "noisy_mocap.yaml"
            path.write_text("name: noisy_mocap\n" + NOISY, encoding="utf-8")
            scenario = f"realistic,{path}"
        t0 = time.perf_counter()
        s = run_sim(cfg, make_trajectory("lemniscate"), controller, scenario=scenario, duration_s=duration_s,
                    seed=seed, run_root=tmp)
        wall = time.perf_counter() - t0
    lb = s.get("latency_budget_ms") or {}
    return {"cell": key, "controller": controller, "outcome": s.get("outcome"), "truth_rmse_m": s.get("truth_rmse_m"),
            "truth_max_error_m": s.get("truth_max_error_m"), "rmse_m": s.get("rmse_m"),
            "capture_to_send_ms": (s.get("capture_to_send_ms") or {}),
            "capture_to_receive_ms": (lb.get("capture_to_receive") or {}),
            "velocity_lag_ms": (lb.get("velocity_filter_lag") or {}), "vision_relayed": s.get("vision_relayed"),
            "px4_vision_fused": (s.get("px4_vision") or {}).get("fused"), "wall_s": round(wall, 1)}


def _job(args):
    return run_cell(*args)


def run_matrix(duration_s: float = 20.0, seed: int = 1, workers: int = 1, cells=None, config=None) -> list[dict]:
    from nrd.bench.matrix import run_cells

    jobs = [(k, c, duration_s, seed, config) for k in (cells or CELLS) for c in CONTROLLERS]
    return run_cells(jobs, _job, workers=workers, in_order=True)


def _fmt(v, nd=3) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def markdown(rows: list[dict], duration_s: float, wall_s: float, workers: int) -> str:
    out = ["| pose set-up | controller | outcome | RMSE vs truth (m) | max vs truth (m) | RMSE vs measured (m) | "
           "capture-to-send median / p99 (ms) | velocity lag (ms) | vision fused by PX4 |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c2s = r["capture_to_send_ms"]
        lag = r["velocity_lag_ms"].get("median")
        out.append(f"| {r['cell']} | {r['controller']} | {r['outcome']} | {_fmt(r['truth_rmse_m'])} | "
                   f"{_fmt(r['truth_max_error_m'])} | {_fmt(r['rmse_m'])} | {_fmt(c2s.get('median'), 1)} / "
                   f"{_fmt(c2s.get('p99'), 1)} | {_fmt(lag, 1)} | {r['px4_vision_fused'] if r['px4_vision_fused'] is not None else '-'} |")
    out.append("")
    out.append(f"{len(rows)} lockstep missions of {duration_s:g} s tracking, {wall_s:.0f} s wall on {workers} "
               f"worker(s): `nrd bench mocap --workers {workers} --write-docs`.")
    return "\n".join(out)


def _cmd(args) -> int:
    t0 = time.perf_counter()
    cells = args.cells.split(",") if args.cells else None
    for k in cells or ():
        if k not in CELLS:
            raise ValueError(f"--cells: unknown cell {k!r}; cells: {', '.join(CELLS)}")
    rows = run_matrix(args.duration, args.seed, args.workers, cells, args.config)
    wall = time.perf_counter() - t0
    table = markdown(rows, args.duration, wall, args.workers)
    if args.json:
        print(json.dumps({"rows": rows, "wall_s": round(wall, 1)}))
    else:
        print(table)
    if args.write_docs:
        from nrd.bench.matrix import replace_docs_block

        p = Path(args.write_docs)
        text = p.read_text(encoding="utf-8") if p.exists() else ""
        start, end = "<!-- bench mocap -->", "<!-- /bench mocap -->"
        new = replace_docs_block(text, start, end, table)
        text = new if new is not None else text + "\n" + f"{start}\n{table}\n{end}" + "\n"
        p.write_text(text, encoding="utf-8")
    return 0 if all(r["outcome"] == "completed" for r in rows) else 1


def add_parser(bench_sub) -> None:
    """``nrd bench mocap [--duration S] [--workers N] [--cells K,...] [--json] [--write-docs [PATH]]``."""
    from nrd.cli_types import duration_s, seed, worker_count

    p = bench_sub.add_parser("mocap", help="mocap poses (NatNet, QTM; velocity filter vs PX4's) against PX4's "
                                           "ODOMETRY, RMSE against sitl_mock's truth (issue #13)")
    p.add_argument("--duration", type=duration_s, default=20.0, help="tracking time per mission, s (default 20)")
    p.add_argument("--seed", type=seed, default=1)
    p.add_argument("--workers", type=worker_count, default=1, help="flights in parallel processes (default 1)")
    p.add_argument("--cells", default=None, help=f"comma-separated: {', '.join(CELLS)} (default all)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--write-docs", nargs="?", const="docs/mocap.md", default=None, metavar="PATH",
                   help="also write the table into PATH (default docs/mocap.md)")
    p.set_defaults(func=_cmd)
