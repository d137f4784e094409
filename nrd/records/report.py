"""``nrd report RUN_DIR``: PNG plots and a Markdown summary of one recorded flight.

Input: a run directory written by :class:`nrd.records.flightlog.FlightLog` --
``ticks.csv`` (required; header = :data:`nrd.records.ticks_schema.LOG_COLUMNS`),
``events.jsonl`` and ``summary.json`` (optional: a crashed run may lack them).
Output (next to the log, or in ``out_dir``), rendered headless with
matplotlib's Agg canvas (no display, no pyplot global state):

* ``path.png``   -- flown vs reference: 3D (north x, east y, height -z), top
  view (east y, north x) and side view (east y, height -z); NED, height = -z.
* ``error.png``  -- tracking error |p - r| and p - r per axis over time, the
  mission phases shaded.
* ``commands.png`` -- commanded body rates u_p, u_q, u_r against the barrier
  limits (+-0.8 rad/s in the paper, Algorithm 1; read from summary.json when it
  holds them) and thrust in N and normalized (throttle, limits 0..1).
* ``timing.png`` -- controller compute time, loop jitter, pose-to-command latency.
* ``report.md``  -- the summary.json numbers in a table, the PNG links, the
  mode changes and guard events.

Every problem with the input is a :class:`ReportError` (a ``ValueError``) naming
the file and what is wrong; nothing is drawn before the whole log is read.

The time plots (error, commands, timing) start at the mission's start: t = 0 at the flight's first logged tick
(:attr:`FlightRecord.t_mission`; the log records no other start time).  ticks.csv stamps the daemon's clock, which
in a real-time ``nrd fly`` is the host's monotonic time (a fresh flight's first stamp was 306 s).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from nrd.records.flightlog import EVENTS_FILE, SUMMARY_FILE, TICKS_FILE

__all__ = ["ReportError", "FlightRecord", "read_run", "write_report", "rate_limits", "phase_spans",
           "DEFAULT_RATE_LIMIT_RADPS", "PLOT_FILES", "REPORT_FILE"]

#: the paper's body-rate barrier |p|, |q|, |r| <= 0.8 rad/s (Algorithm 1; configs/sim.yaml rate_limit_radps)
DEFAULT_RATE_LIMIT_RADPS = (0.8, 0.8, 0.8)
PLOT_FILES = ("path.png", "error.png", "commands.png", "timing.png")
REPORT_FILE = "report.md"

#: text columns of ticks.csv; every other column must parse as a float ("nan" and "" = NaN)
TEXT_COLUMNS = ("phase", "mode", "guard")


class ReportError(ValueError):
    """The run directory cannot be reported (missing, unreadable or corrupt file)."""


@dataclass
class FlightRecord:
    """One run read back: numeric columns as float arrays, text columns as string lists."""

    run_dir: Path
    num: dict[str, np.ndarray]
    text: dict[str, list[str]]
    events: list[dict]
    summary: Optional[dict]
    notes: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(self.num["t_s"].shape[0])

    @property
    def t_mission(self) -> np.ndarray:
        """Seconds since the flight's first logged tick (the mission's start): the plots' time axis."""
        t = self.num["t_s"]
        return t - t[0]


def _log_columns() -> tuple[str, ...]:
    from nrd.records.ticks_schema import LOG_COLUMNS

    return tuple(LOG_COLUMNS)


def _read_ticks(path: Path, notes: list[str]) -> tuple[dict[str, np.ndarray], dict[str, list[str]]]:
    """Parse ticks.csv strictly: the header must hold every LOG_COLUMNS name, every row one value per
    column, every non-text value a float.  A last line without its newline (a run cut off while
    writing) is dropped with a note."""
    if not path.is_file():
        raise ReportError(f"{path}: not found; a run directory written by nrd holds {TICKS_FILE}")
    try:
        raw = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: cannot be read ({exc})") from None
    if not raw.strip():
        raise ReportError(f"{path}: empty file (no header, no rows); the flight log holds nothing to report")
    lines = raw.splitlines(keepends=True)
    if len(lines) > 1 and not lines[-1].endswith("\n"):
        notes.append(f"{TICKS_FILE}: the last line was cut off (no newline) and is left out")
        lines = lines[:-1]
    rows = list(csv.reader(lines))
    header = [h.strip() for h in rows[0]]
    expected = _log_columns()
    missing = [c for c in expected if c not in header]
    if missing:
        raise ReportError(f"{path}: wrong header: missing column(s) {', '.join(missing)}; "
                          f"expected the nrd flight log columns ({', '.join(expected[:4])}, ...)")
    if len(set(header)) != len(header):
        dup = sorted({c for c in header if header.count(c) > 1})
        raise ReportError(f"{path}: wrong header: duplicate column(s) {', '.join(dup)}")
    body = [r for r in rows[1:] if r]
    if not body:
        raise ReportError(f"{path}: no data rows after the header (empty log); the run recorded no tick")
    ncol = len(header)
    idx = {c: header.index(c) for c in expected}
    num_cols = [c for c in expected if c not in TEXT_COLUMNS]
    data = np.empty((len(body), len(num_cols)), dtype=float)
    text: dict[str, list[str]] = {c: [] for c in TEXT_COLUMNS}
    for k, row in enumerate(body):
        line_no = k + 2
        if len(row) != ncol:
            raise ReportError(f"{path}: line {line_no} has {len(row)} values for {ncol} columns (corrupt row)")
        for j, c in enumerate(num_cols):
            s = row[idx[c]].strip()
            if s == "":
                data[k, j] = math.nan
                continue
            try:
                data[k, j] = float(s)
            except ValueError:
                raise ReportError(f"{path}: line {line_no}, column {c}: {s!r} is not a number") from None
        for c in TEXT_COLUMNS:
            text[c].append(row[idx[c]])
    num = {c: data[:, j].copy() for j, c in enumerate(num_cols)}
    t = num["t_s"]
    if not np.all(np.isfinite(t)):
        bad = int(np.argmax(~np.isfinite(t))) + 2
        raise ReportError(f"{path}: line {bad}, column t_s: time must be a finite number")
    if np.any(np.diff(t) < 0.0):
        bad = int(np.argmax(np.diff(t) < 0.0)) + 3
        raise ReportError(f"{path}: line {bad}, column t_s: time goes backwards (corrupt or concatenated log)")
    return num, text


def _read_events(path: Path, notes: list[str]) -> list[dict]:
    if not path.is_file():
        notes.append(f"{EVENTS_FILE} not found: no mode changes or guard events listed")
        return []
    events = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: cannot be read ({exc})") from None
    for k, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            ev = json.loads(line)
        except json.JSONDecodeError as exc:
            if k == len(lines):  # the last line of a run cut off while writing
                notes.append(f"{EVENTS_FILE}: the last line is incomplete and is left out")
                continue
            raise ReportError(f"{path}: line {k} is not JSON ({exc.msg})") from None
        if not isinstance(ev, dict) or "kind" not in ev:
            raise ReportError(f"{path}: line {k} is not an event object with a 'kind'")
        events.append(ev)
    return events


def _read_summary(path: Path, notes: list[str]) -> Optional[dict]:
    if not path.is_file():
        notes.append(f"{SUMMARY_FILE} not found (the run did not finish?): no summary numbers")
        return None
    try:
        s = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: cannot be read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise ReportError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(s, dict):
        raise ReportError(f"{path}: expected a JSON object, got {type(s).__name__}")
    return s


def read_run(run_dir: str | Path) -> FlightRecord:
    """Read and check a run directory; :class:`ReportError` naming the file and the problem."""
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise ReportError(f"{run_dir}: no such directory; pass a run directory (e.g. runs/20260101-120000-hover-nr)")
    if not run_dir.is_dir():
        raise ReportError(f"{run_dir}: not a directory; pass the run directory that holds {TICKS_FILE}")
    notes: list[str] = []
    num, text = _read_ticks(run_dir / TICKS_FILE, notes)
    events = _read_events(run_dir / EVENTS_FILE, notes)
    summary = _read_summary(run_dir / SUMMARY_FILE, notes)
    return FlightRecord(run_dir, num, text, events, summary, notes)


def rate_limits(summary: Optional[dict]) -> tuple[tuple[float, float, float], bool]:
    """(|p|, |q|, |r| limits in rad/s, found in summary).  Looks for ``rate_limit_radps`` /
    ``rate_limits_radps`` at the top level, under ``limits`` or ``config.controller``; else the
    paper's 0.8 rad/s."""
    s = summary or {}
    candidates = [s.get("rate_limit_radps"), s.get("rate_limits_radps"),
                  (s.get("limits") or {}).get("rate_radps") if isinstance(s.get("limits"), dict) else None,
                  ((s.get("config") or {}).get("controller") or {}).get("rate_limit_radps")
                  if isinstance(s.get("config"), dict) else None]
    for c in candidates:
        if c is None:
            continue
        vals = [c] * 3 if isinstance(c, (int, float)) else list(c) if isinstance(c, (list, tuple)) else []
        if len(vals) == 3 and all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in vals):
            return (float(vals[0]), float(vals[1]), float(vals[2])), True
    return DEFAULT_RATE_LIMIT_RADPS, False


def phase_spans(t: np.ndarray, phases: Sequence[str]) -> list[tuple[str, float, float]]:
    """Contiguous runs of one phase as (phase, t_start, t_end); t_end = the next run's start."""
    spans: list[tuple[str, float, float]] = []
    start = 0
    for k in range(1, len(phases) + 1):
        if k == len(phases) or phases[k] != phases[start]:
            t_end = float(t[k]) if k < len(phases) else float(t[-1])
            spans.append((phases[start], float(t[start]), t_end))
            start = k
    return spans


# --- figures -------------------------------------------------------------------------------------


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path, dpi: int) -> Path:
    fig.savefig(path, dpi=dpi, format="png")
    return path


def _title(rec: FlightRecord) -> str:
    s = rec.summary or {}
    parts = [str(s.get(k)) for k in ("traj", "controller", "vehicle") if s.get(k) is not None]
    return (" / ".join(parts) or rec.run_dir.name) + (f": {s['outcome']}" if s.get("outcome") else "")


def _plot_path(rec: FlightRecord, path: Path, dpi: int) -> Path:
    n = rec.num
    px, py, pz, rx, ry, rz = (n[c] for c in ("px", "py", "pz", "rx", "ry", "rz"))
    track = np.array([p == "track" for p in rec.text["phase"]])
    fig = _figure((15.0, 5.0))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax_top = fig.add_subplot(1, 3, 2)
    ax_side = fig.add_subplot(1, 3, 3)
    views = ((ax_top, "top view", lambda x, y, z: (y, x), ("east y [m]", "north x [m]")),
             (ax_side, "side view", lambda x, y, z: (y, -z), ("east y [m]", "height -z [m]")))
    ax3.plot(px, py, -pz, color="0.6", linewidth=0.8, label="flown (whole flight)")
    if track.any():
        ax3.plot(np.where(track, px, np.nan), np.where(track, py, np.nan), np.where(track, -pz, np.nan),
                 color="tab:blue", linewidth=1.0, label="flown (tracking)")
    ax3.plot(rx, ry, -rz, color="black", linestyle="--", linewidth=1.0, label="reference")
    ax3.set_xlabel("north x [m]")
    ax3.set_ylabel("east y [m]")
    ax3.set_zlabel("height -z [m]")
    ax3.set_title("3D")
    ax3.legend(loc="upper left", fontsize=7)
    for ax, name, proj, (xl, yl) in views:
        h, v = proj(px, py, pz)
        ax.plot(h, v, color="0.6", linewidth=0.8, label="flown (whole flight)")
        if track.any():
            ht, vt = proj(np.where(track, px, np.nan), np.where(track, py, np.nan), np.where(track, pz, np.nan))
            ax.plot(ht, vt, color="tab:blue", linewidth=1.0, label="flown (tracking)")
        hr, vr = proj(rx, ry, rz)
        ax.plot(hr, vr, color="black", linestyle="--", linewidth=1.0, label="reference")
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    ax_top.legend(fontsize=7)
    fig.suptitle(_title(rec))
    fig.tight_layout()
    return _save(fig, path, dpi)


_TIME_LABEL = "time since the mission's start (first tick) [s]"


def _shade_phases(ax, rec: FlightRecord, legend: bool = False) -> None:
    spans = phase_spans(rec.t_mission, rec.text["phase"])
    order: list[str] = []
    for name, _, _ in spans:
        if name not in order:
            order.append(name)
    from matplotlib import colormaps

    cmap = colormaps["tab20"]
    seen = set()
    for name, t0, t1 in spans:
        if t1 <= t0:
            continue
        label = name if legend and name not in seen else None
        seen.add(name)
        ax.axvspan(t0, t1, color=cmap(order.index(name) % 20), alpha=0.18, linewidth=0, label=label)


def _plot_error(rec: FlightRecord, path: Path, dpi: int) -> Path:
    n = rec.num
    t = rec.t_mission
    e = np.column_stack([n["px"] - n["rx"], n["py"] - n["ry"], n["pz"] - n["rz"]])
    fig = _figure((12.0, 6.0))
    ax1, ax2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    _shade_phases(ax1, rec, legend=True)
    ax1.plot(t, n["err_m"], color="tab:blue", linewidth=1.0, label="|p - r| (err_m)")
    s = rec.summary or {}
    if s.get("rmse_m") is not None:
        ax1.set_title(f"tracking error; RMSE {s['rmse_m']:.3f} m after a {s.get('transient_s', 0):g} s transient")
    else:
        ax1.set_title("tracking error")
    ax1.set_ylabel("error [m]")
    ax1.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    _shade_phases(ax2, rec)
    for i, (a, c) in enumerate(zip("xyz", ("tab:red", "tab:green", "tab:purple"))):
        ax2.plot(t, e[:, i], color=c, linewidth=0.8, label=f"p{a} - r{a}")
    ax2.set_ylabel("error per axis [m] (NED)")
    ax2.set_xlabel(_TIME_LABEL)
    ax2.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    fig.suptitle(_title(rec))
    fig.tight_layout()
    return _save(fig, path, dpi)


def _plot_commands(rec: FlightRecord, path: Path, dpi: int) -> Path:
    n = rec.num
    t = rec.t_mission
    limits, found = rate_limits(rec.summary)
    src = "summary.json" if found else "default, paper"
    fig = _figure((12.0, 9.0))
    axes = [fig.add_subplot(4, 1, k + 1) for k in range(4)]
    for ax, col, lim, name in zip(axes[:3], ("u_p", "u_q", "u_r"), limits, ("roll rate p", "pitch rate q", "yaw rate r")):
        _shade_phases(ax, rec)
        ax.plot(t, n[col], color="tab:blue", linewidth=0.9, label=f"{col} commanded")
        ax.axhline(lim, color="tab:red", linestyle="--", linewidth=1.0, label=f"barrier +-{lim:g} rad/s ({src})")
        ax.axhline(-lim, color="tab:red", linestyle="--", linewidth=1.0)
        ax.set_ylabel(f"{name} [rad/s]")
        ax.legend(fontsize=7, ncol=5, loc="upper right")
    ax = axes[3]
    _shade_phases(ax, rec)
    ax.plot(t, n["u_thrust_n"], color="tab:blue", linewidth=0.9, label="thrust [N]")
    ax.set_ylabel("thrust [N]")
    ax.set_xlabel(_TIME_LABEL)
    axn = ax.twinx()
    axn.plot(t, n["throttle"], color="tab:orange", linewidth=0.8, label="throttle (normalized)")
    for lim in (0.0, 1.0):
        axn.axhline(lim, color="tab:orange", linestyle=":", linewidth=0.8)
    sat = n["thrust_sat"] > 0.5
    if sat.any():
        axn.fill_between(t, 0.0, 1.0, where=sat, color="tab:red", alpha=0.2, label="thrust saturated")
    axn.set_ylabel("throttle [0..1]")
    axn.set_ylim(-0.05, 1.05)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = axn.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right")
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.suptitle(_title(rec) + ": commands (phases shaded as in error.png)")
    fig.tight_layout()
    return _save(fig, path, dpi)


def _plot_timing(rec: FlightRecord, path: Path, dpi: int) -> Path:
    n = rec.num
    t = rec.t_mission
    s = rec.summary or {}
    fig = _figure((12.0, 7.0))
    rows = (("compute_us", "compute [us]", "compute_us"), ("jitter_ms", "loop jitter [ms]", "loop_jitter_ms"),
            ("latency_ms", "pose-to-command latency [ms]", "latency_ms"))
    for k, (col, label, key) in enumerate(rows):
        ax = fig.add_subplot(3, 1, k + 1)
        ax.plot(t, n[col], color="tab:blue", linewidth=0.6, marker=".", markersize=1.5, linestyle="none")
        stats = s.get(key) if isinstance(s.get(key), dict) else {}
        if stats.get("median") is not None:
            ax.axhline(stats["median"], color="black", linewidth=0.8, label=f"median {stats['median']:.3g}")
        if stats.get("p99") is not None:
            ax.axhline(stats["p99"], color="tab:red", linestyle="--", linewidth=0.8, label=f"p99 {stats['p99']:.3g}")
        if stats:
            ax.legend(fontsize=7, loc="upper right")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if k == 2:
            ax.set_xlabel(_TIME_LABEL)
    fig.suptitle(_title(rec) + ": loop timing")
    fig.tight_layout()
    return _save(fig, path, dpi)


# --- markdown --------------------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(_fmt(x) for x in v) if v else "none"
    return str(v).replace("|", "\\|")


def _markdown(rec: FlightRecord, plots: Sequence[Path]) -> str:
    s = rec.summary
    t = rec.num["t_s"]
    out = [f"# Flight report: {_title(rec)}", "",
           f"Run directory: `{rec.run_dir}`; {rec.n} ticks, t = {t[0]:g} .. {t[-1]:g} s (the log's stamps; the "
           f"plots' time axis is 0 .. {t[-1] - t[0]:g} s from the first tick).", ""]
    if s is not None:
        rmse = s.get("rmse_m")
        out.append(f"**Outcome: {s.get('outcome', 'n/a')}**"
                   + (f" ({s['abort_reason']})" if s.get("abort_reason") else "")
                   + (f"; tracking RMSE {rmse:.4f} m" if isinstance(rmse, (int, float))
                      else "; tracking RMSE n/a (no tracking sample after the transient)")
                   + ".")
        out += ["", "| summary.json | value |", "|---|---|"]
        link = None
        for key, v in s.items():
            if key == "link":
                link = v
                continue
            if isinstance(v, dict):
                for sub, sv in v.items():
                    out.append(f"| {key}.{sub} | {_fmt(sv)} |")
            else:
                out.append(f"| {key} | {_fmt(v)} |")
        if isinstance(link, dict) and link:
            out += ["", "<details><summary>link counters</summary>", "", "| link | value |", "|---|---|"]
            out += [f"| {k} | {_fmt(v)} |" for k, v in link.items()]
            out += ["", "</details>"]
    limits, found = rate_limits(s)
    src = "from summary.json" if found else "default, the paper +-0.8 rad/s; summary.json holds none"
    out += ["", f"Body-rate barrier limits drawn: {', '.join(f'{x:g}' for x in limits)} rad/s ({src}).", ""]
    out.append("## Plots")
    out.append("")
    for p in plots:
        out += [f"![{p.stem}]({p.name})", ""]
    changes = [e for e in rec.events if e.get("kind") in ("mode", "guard", "phase", "abort", "exception")]
    if changes:
        out += ["## Mode changes and guard events", "", "| t [s] | kind | detail |", "|---|---|---|"]
        for e in changes[:200]:
            detail = ", ".join(f"{k}={_fmt(v)}" for k, v in e.items() if k not in ("t", "kind"))
            out.append(f"| {_fmt(e.get('t'))} | {e.get('kind')} | {detail} |")
        if len(changes) > 200:
            out.append(f"| | | ... {len(changes) - 200} more in {EVENTS_FILE} |")
        out.append("")
    if rec.notes:
        out += ["## Notes", ""] + [f"- {note}" for note in rec.notes] + [""]
    return "\n".join(out).rstrip() + "\n"


def write_report(run_dir: str | Path, out_dir: str | Path | None = None, *, dpi: int = 100) -> dict:
    """Read ``run_dir``, write the PNGs and ``report.md`` into ``out_dir`` (default ``run_dir``).

    Returns ``{"report": Path, "plots": [Path, ...], "notes": [str, ...]}``.  Raises
    :class:`ReportError` (bad input) before anything is written.
    """
    rec = read_run(run_dir)
    out = Path(out_dir) if out_dir is not None else rec.run_dir
    if out.exists() and not out.is_dir():
        raise ReportError(f"{out}: exists and is not a directory; pass a directory for the report")
    out.mkdir(parents=True, exist_ok=True)
    plots = []
    for name, fn in zip(PLOT_FILES, (_plot_path, _plot_error, _plot_commands, _plot_timing)):
        plots.append(fn(rec, out / name, dpi))
    report = out / REPORT_FILE
    report.write_text(_markdown(rec, plots), encoding="utf-8")
    return {"report": report, "plots": plots, "notes": list(rec.notes)}
