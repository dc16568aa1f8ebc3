"""README examples that the README says the test suite runs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_block(marker: str) -> str:
    """The python block right after ``<!-- readme-example: marker -->``."""
    text = README.read_text(encoding="utf-8")
    found = re.search(rf"<!-- readme-example: {marker} -->\n```python\n(.*?)```", text, re.S)
    assert found, f"README has no example {marker!r}"
    return found.group(1)


def test_the_recording_readback_example_runs(tmp_path: Path) -> None:
    code = readme_block("recording-readback")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "error_m" in out.stdout and "sigma_x_m" in out.stdout
    assert (tmp_path / "evader.rrd").stat().st_size > 0
    assert (tmp_path / "evader_error.png").stat().st_size > 0


def test_the_registry_example_runs(tmp_path: Path) -> None:
    code = readme_block("registry")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("EpisodeResult(seed=0")


def test_the_controller_example_runs(tmp_path: Path) -> None:
    code = readme_block("controller")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() in {"captured", "cleared", "timeout"}
