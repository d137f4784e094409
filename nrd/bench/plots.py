"""Benchmark figures (matplotlib, Agg backend: headless, no display needed).

:func:`plot_row` draws one trajectory of ``nrd bench paper``: left, the flown
paths of every controller and the reference in the trajectory's plane (top
view east-north for a horizontal trajectory, east-height for a vertical one;
height = -z, NED); right, the 3D tracking error |p - r| over tracking time with
the RMSE window's start marked.  Data: each run's ``ticks.csv`` tracking rows.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

__all__ = ["plot_row", "trajectory_plane", "COLORS", "controller_color"]

#: the established controllers' colours (kept so figures stay comparable across runs)
_FIXED_COLORS = {"nr": "tab:blue", "nr-plus": "tab:green", "nr-variants": "tab:purple", "px4": "tab:red",
                 "px4-ff": "tab:orange"}
#: colours for any other controller, picked by a stable hash of its name
_SPARE_COLORS = ("tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray", "darkgoldenrod", "teal", "navy")


def controller_color(name: str) -> str:
    """The colour of controller ``name`` in every figure: fixed for the established ones, else deterministic
    (CRC-32 of the name: the same in every run and process, unlike ``hash``)."""
    import zlib

    fixed = _FIXED_COLORS.get(name)
    return fixed if fixed is not None else _SPARE_COLORS[zlib.crc32(name.encode("utf-8")) % len(_SPARE_COLORS)]


def _registry_colors() -> dict[str, str]:
    from nrd.controllers.registry import CONTROLLER_NAMES

    return {n: controller_color(n) for n in CONTROLLER_NAMES}


#: one colour per registered controller, the same in every figure
COLORS = _registry_colors()


def trajectory_plane(rx: Sequence[float], ry: Sequence[float], rz: Sequence[float]) -> str:
    """"xy" (horizontal) or "yz" / "xz" (vertical): the plane of the two axes the reference spans most.

    The normal is the axis with the smallest reference spread (peak-to-peak).
    """
    spread = [float(np.ptp(np.asarray(a, dtype=float))) if len(a) else 0.0 for a in (rx, ry, rz)]
    normal = int(np.argmin(spread))
    return ("yz", "xz", "xy")[normal]


def _plane_coords(track: Mapping[str, Sequence[float]], plane: str, prefix: str) -> tuple[np.ndarray, np.ndarray]:
    """(horizontal, vertical) plot coordinates: xy -> (east y, north x); yz -> (y, -z); xz -> (x, -z)."""
    x, y, z = (np.asarray(track[prefix + a], dtype=float) for a in "xyz")
    if plane == "xy":
        return y, x
    if plane == "yz":
        return y, -z
    return x, -z


_LABELS = {"xy": ("east y [m]", "north x [m]"), "yz": ("east y [m]", "height -z [m]"),
           "xz": ("north x [m]", "height -z [m]")}


def plot_row(row: Mapping, tracks: Mapping[str, Mapping[str, Sequence[float]]], path: str | Path, *,
             transient_s: float, dpi: int = 80) -> Path:
    """Write the figure of one benchmark row to ``path`` (PNG); the path.

    ``row``: a results.json row (label, period_s, runs{controller: {rmse_m}}).
    ``tracks``: controller -> {t, px, py, pz, rx, ry, rz} (:func:`nrd.bench.paper.read_track`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, (ax_path, ax_err) = plt.subplots(1, 2, figsize=(10.0, 4.0), gridspec_kw={"width_ratios": [1.0, 1.5]})
    try:
        ref = next((tr for tr in tracks.values() if len(tr.get("t", ()))), None)
        plane = trajectory_plane(ref["rx"], ref["ry"], ref["rz"]) if ref is not None else "xy"
        if ref is not None:
            h, v = _plane_coords(ref, plane, "r")
            ax_path.plot(h, v, color="black", linestyle="--", linewidth=1.0, alpha=0.8, label="reference", zorder=5)
        for name, tr in tracks.items():
            if not len(tr.get("t", ())):
                continue
            color = controller_color(name)
            run = row.get("runs", {}).get(name, {})
            rmse = run.get("rmse_m")
            label = name + ("" if rmse is None else f" ({rmse:.3f} m)")
            h, v = _plane_coords(tr, plane, "p")
            ax_path.plot(h, v, color=color, linewidth=0.8, label=label)
            p = np.column_stack([tr["px"], tr["py"], tr["pz"]]).astype(float)
            r = np.column_stack([tr["rx"], tr["ry"], tr["rz"]]).astype(float)
            ax_err.plot(np.asarray(tr["t"], dtype=float), np.linalg.norm(p - r, axis=1), color=color,
                        linewidth=0.8, label=label)
        hl, vl = _LABELS[plane]
        ax_path.set_xlabel(hl)
        ax_path.set_ylabel(vl)
        ax_path.set_aspect("equal", adjustable="datalim")
        ax_path.grid(True, linewidth=0.3)
        ax_path.legend(fontsize=7, loc="best")
        ax_path.set_title("flown vs reference", fontsize=9)
        ax_err.axvline(transient_s, color="gray", linestyle=":", linewidth=1.0)
        ax_err.set_xlabel("tracking time [s] (RMSE window right of the dotted line)")
        ax_err.set_ylabel("3D error |p - r| [m]")
        ax_err.set_ylim(bottom=0.0)
        ax_err.grid(True, linewidth=0.3)
        ax_err.legend(fontsize=7, loc="upper right")
        ax_err.set_title("tracking error", fontsize=9)
        fig.suptitle(f"{row.get('label', '')} ({row.get('period_s', 0.0):.2f} s)", fontsize=10)
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        fig.savefig(buf, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    _write_small_png(buf.getvalue(), path)
    return path


def _write_small_png(png: bytes, path: Path, colors: int = 64) -> None:
    """Re-encode as a palette PNG (line plots need few colours): about 3x smaller files for the docs."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        im.convert("RGB").quantize(colors=colors).save(path, format="PNG", optimize=True)
