"""The README's Python example runs as printed and flies the circle."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def test_readme_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    assert blocks, "README has no python example"
    exec(compile(blocks[0], "README.md", "exec"), {})
    out = capsys.readouterr().out
    rmse = float(re.search(r"RMSE ([0-9.]+) m", out).group(1))
    assert rmse < 0.35  # the paper's hardware figure for this row is 0.168 m


def test_readme_names_the_ci_test_command():
    ci = (README.parent / ".ci" / "run").read_text(encoding="utf-8")
    assert "pytest" in ci and 'pip install -e ".[test]"' in README.read_text(encoding="utf-8")


def test_readme_nr_plus_example_runs(capsys):
    """The library example for nr-plus (second python block): flies the circle facing east, says its fallback."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    block = next(b for b in blocks if "NRPlus(" in b)
    exec(compile(block, "README.md", "exec"), {})
    out = capsys.readouterr().out
    rmse = float(re.search(r"RMSE ([0-9.]+) m", out).group(1))
    assert rmse < 0.1
    assert "0.8 [" in out and "beyond the barrier limits" in out
