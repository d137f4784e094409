"""``nrd report``: PNGs and report.md from a real recorded lockstep flight; clear errors on bad input."""

from __future__ import annotations

import dataclasses
import shutil
import struct

import numpy as np
import pytest

from nrd.cli import main
from nrd.records.ticks_schema import LOG_COLUMNS
from nrd.records.report import (
    DEFAULT_RATE_LIMIT_RADPS,
    PLOT_FILES,
    ReportError,
    phase_spans,
    rate_limits,
    read_run,
    write_report,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A real 3 s hover in lockstep; transient 1 s so the summary holds an RMSE."""
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    cfg = load_app_config(None)
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, transient_s=1.0))
    summary = run_sim(cfg, make_trajectory("hover"), duration_s=3.0, run_root=tmp_path_factory.mktemp("runs"))
    assert summary["outcome"] == "completed"
    assert summary["rmse_m"] is not None
    return summary["log_dir"], summary


@pytest.fixture(scope="module")
def report(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return write_report(run_dir[0], out), out


def _png_size(path):
    """(width, height) from the IHDR chunk (PNG spec: bytes 16..24, big-endian)."""
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_pngs_exist_and_are_valid(report):
    result, out = report
    assert [p.name for p in result["plots"]] == list(PLOT_FILES)
    for name in PLOT_FILES:
        p = out / name
        assert p.is_file()
        assert p.read_bytes()[:8] == PNG_MAGIC
        assert p.stat().st_size > 5000, name
        w, h = _png_size(p)
        assert w >= 600 and h >= 300, (name, w, h)


def test_report_md_holds_summary_numbers_and_links(report, run_dir):
    result, out = report
    summary = run_dir[1]
    md = result["report"].read_text()
    assert result["report"] == out / "report.md"
    assert f"{summary['rmse_m']:.4f}" in md  # the headline RMSE, 4 decimals
    assert f"| rmse_m | {summary['rmse_m']:.4g} |" in md  # and in the table
    assert "Outcome: completed" in md
    assert "| outcome | completed |" in md
    assert "| compute_us.median |" in md and "| latency_ms.p99 |" in md
    for name in PLOT_FILES:
        assert f"]({name})" in md
    assert "| mode |" in md  # the mode-change table from events.jsonl


def test_report_defaults_next_to_the_log(run_dir, tmp_path):
    src = tmp_path / "run"
    shutil.copytree(run_dir[0], src)
    assert main(["report", str(src)]) == 0
    assert (src / "report.md").is_file()
    for name in PLOT_FILES:
        assert (src / name).read_bytes()[:8] == PNG_MAGIC


def test_read_run_round_trips_the_csv(run_dir):
    rec = read_run(run_dir[0])
    with open(f"{run_dir[0]}/ticks.csv", encoding="utf-8") as f:
        lines = f.read().splitlines()
    assert rec.n == len(lines) - 1
    assert rec.text["phase"][-1] == "done"
    assert "track" in rec.text["phase"]
    # err_m is |p - r|, written by the daemon: check against the logged positions
    n = rec.num
    e = np.sqrt((n["px"] - n["rx"]) ** 2 + (n["py"] - n["ry"]) ** 2 + (n["pz"] - n["rz"]) ** 2)
    ok = np.isfinite(n["err_m"])
    assert ok.sum() > 100
    np.testing.assert_allclose(n["err_m"][ok], e[ok], rtol=1e-6, atol=1e-9)


def test_rate_limits_from_summary_or_paper_default():
    assert rate_limits(None) == (DEFAULT_RATE_LIMIT_RADPS, False)
    assert rate_limits({"rate_limit_radps": [0.5, 0.6, 0.7]}) == ((0.5, 0.6, 0.7), True)
    assert rate_limits({"config": {"controller": {"rate_limit_radps": 1.2}}}) == ((1.2, 1.2, 1.2), True)
    assert rate_limits({"rate_limit_radps": "fast"}) == (DEFAULT_RATE_LIMIT_RADPS, False)
    assert DEFAULT_RATE_LIMIT_RADPS == (0.8, 0.8, 0.8)


def test_phase_spans():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    assert phase_spans(t, ["a", "a", "b", "b", "c"]) == [("a", 0.0, 2.0), ("b", 2.0, 4.0), ("c", 4.0, 4.0)]


def _shift_stamps(src, dst, offset_s: float) -> list[list[str]]:
    """Copy the run to ``dst`` with every ticks.csv stamp ``offset_s`` later (as a real-time ``nrd fly`` stamps its
    host's monotonic clock); the rows as written."""
    import csv

    shutil.copytree(src, dst)
    with open(dst / "ticks.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    col = rows[0].index("t_s")
    for row in rows[1:]:
        row[col] = repr(float(row[col]) + offset_s)
    with open(dst / "ticks.csv", "w", newline="", encoding="utf-8") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    return rows


def test_the_time_plots_start_at_the_missions_first_tick_and_name_the_phases(run_dir, tmp_path, monkeypatch):
    import matplotlib.patches as mpatches

    from nrd.records import report as report_mod

    rows = _shift_stamps(run_dir[0], tmp_path / "run", 306.0)
    col, phase_col = rows[0].index("t_s"), rows[0].index("phase")
    stamps = np.array([float(r[col]) for r in rows[1:]])
    assert stamps[0] >= 306.0  # the log's first stamp, as in a fresh nrd fly
    expected_t = stamps - stamps[0]
    # the phase changes, read from the CSV rows: (name, start) relative to the first row
    changes = [(r[phase_col], float(r[col]) - stamps[0]) for k, r in enumerate(rows[1:])
               if k == 0 or r[phase_col] != rows[k][phase_col]]
    ends = [t for _, t in changes[1:]] + [float(expected_t[-1])]
    shaded = [(n, t) for (n, t), end in zip(changes, ends) if end > t]  # a phase of no duration is not drawn
    figures = {}

    def keep(fig, path, dpi):
        figures[path.name] = fig
        return path

    monkeypatch.setattr(report_mod, "_save", keep)
    write_report(tmp_path / "run", tmp_path / "out")
    for name in ("error.png", "commands.png", "timing.png"):
        series = [line.get_xdata() for ax in figures[name].axes for line in ax.lines
                  if len(line.get_xdata()) == len(stamps)]
        assert series, name
        for x in series:  # every time series is drawn against seconds from the first tick
            np.testing.assert_allclose(np.asarray(x, dtype=float), expected_t, atol=1e-9, err_msg=name)
    for name in ("error.png", "commands.png"):  # the phases shaded from 0, at the CSV's phase changes
        for ax in figures[name].axes:
            spans = [p for p in ax.patches if isinstance(p, mpatches.Rectangle)]
            if not spans:
                continue
            starts = sorted(p.get_x() for p in spans)
            assert starts[0] == pytest.approx(0.0, abs=1e-9), name
            np.testing.assert_allclose(starts, [t for _, t in shaded], atol=1e-9, err_msg=name)
    labels = {t.get_text() for t in figures["error.png"].axes[0].get_legend().get_texts()}
    assert labels - {"|p - r| (err_m)"} == {n for n, _ in shaded} and "track" in labels  # marked by name


# --- bad input -------------------------------------------------------------------------------------


def _copy(run_dir, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(run_dir[0], dst)
    return dst


def _expect(path, *fragments):
    with pytest.raises(ReportError) as info:
        write_report(path)
    msg = str(info.value)
    for f in fragments:
        assert f in msg, msg
    return msg


def test_missing_dir(tmp_path):
    _expect(tmp_path / "nope", str(tmp_path / "nope"), "no such directory")


def test_not_a_dir(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    _expect(f, str(f), "not a directory")


def test_no_ticks_csv(tmp_path):
    _expect(tmp_path, "ticks.csv", "not found")


def test_empty_file(tmp_path):
    (tmp_path / "ticks.csv").write_text("")
    _expect(tmp_path, "ticks.csv", "empty")


def test_header_only(tmp_path):
    (tmp_path / "ticks.csv").write_text(",".join(LOG_COLUMNS) + "\n")
    _expect(tmp_path, "ticks.csv", "no data rows")


def test_wrong_header(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path)
    lines = (d / "ticks.csv").read_text().splitlines(keepends=True)
    lines[0] = lines[0].replace("u_thrust_n", "thrust")
    (d / "ticks.csv").write_text("".join(lines))
    _expect(d, "ticks.csv", "wrong header", "u_thrust_n")


def test_non_numeric_value(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path)
    lines = (d / "ticks.csv").read_text().splitlines(keepends=True)
    cols = lines[0].strip().split(",")
    row = lines[10].rstrip("\n").split(",")
    row[cols.index("px")] = "abc"
    lines[10] = ",".join(row) + "\n"
    (d / "ticks.csv").write_text("".join(lines))
    _expect(d, "ticks.csv", "line 11", "px", "'abc'", "not a number")


def test_short_row(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path)
    lines = (d / "ticks.csv").read_text().splitlines(keepends=True)
    lines[5] = "0.1,track,OFFBOARD\n"
    (d / "ticks.csv").write_text("".join(lines))
    _expect(d, "ticks.csv", "line 6", "3 values")


def test_truncated_last_line_is_dropped_with_a_note(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path)
    text = (d / "ticks.csv").read_text()
    n_rows = len(text.splitlines()) - 1
    (d / "ticks.csv").write_text(text + "27.01,done,OFF")
    rec = read_run(d)
    assert rec.n == n_rows
    assert any("cut off" in note for note in rec.notes)


def test_corrupt_summary(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path)
    (d / "summary.json").write_text("{not json")
    _expect(d, "summary.json", "not valid JSON")


def test_corrupt_events_line(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path)
    lines = (d / "events.jsonl").read_text().splitlines(keepends=True)
    lines.insert(1, "garbage\n")
    (d / "events.jsonl").write_text("".join(lines))
    _expect(d, "events.jsonl", "line 2", "not JSON")


def test_missing_summary_still_reports(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path)
    (d / "summary.json").unlink()
    out = tmp_path / "out"
    result = write_report(d, out)
    md = result["report"].read_text()
    assert "summary.json not found" in md
    assert "default, the paper" in md


def test_nothing_written_on_bad_input(tmp_path):
    (tmp_path / "ticks.csv").write_text("a,b\n1,2\n")
    out = tmp_path / "out"
    with pytest.raises(ReportError):
        write_report(tmp_path, out)
    assert not out.exists()


def test_cli_error_is_one_line_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nrd: error: ")
    assert err.count("\n") == 1 and "Traceback" not in err
    (tmp_path / "ticks.csv").write_text(",".join(LOG_COLUMNS) + "\n")
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nrd: error: ") and "ticks.csv" in err and err.count("\n") == 1


def test_cli_out_is_a_file(run_dir, tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("")
    assert main(["report", run_dir[0], "--out", str(f)]) == 2
    assert "not a directory" in capsys.readouterr().err
