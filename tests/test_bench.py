"""The benchmark scripts run and report what they promise (smoke runs, no timing asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(*args: str) -> str:
    out = subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_accuracy_benchmark_writes_table_and_plot(tmp_path):
    text = run("bench.accuracy", "--quick", "--out", str(tmp_path))
    assert "| curved: two spheres | incremental | 16 |" in text
    assert "smallest separation" in text
    report = (tmp_path / "accuracy.md").read_text()
    assert "python -m bench.accuracy --quick" in report
    assert (tmp_path / "images" / "accuracy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_color_benchmark_prints_rates_and_agreement():
    text = run("bench.color_speed", "20000")
    assert "M colors/s" in text and "max |difference|" in text
