"""The examples the README and the documentation pages say the test suite runs.

An example is the python block right after ``<!-- readme-example: NAME -->``, wherever it
lives: README.md or a page under docs/ (docs/drafts/ excepted: not published yet).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted(p for p in (ROOT / "docs").rglob("*.md")
                                     if "drafts" not in p.relative_to(ROOT / "docs").parts)]


def readme_block(marker: str) -> str:
    """The python block right after ``<!-- readme-example: marker -->`` (exactly one)."""
    found = [m.group(1) for page in PAGES for m in re.finditer(
        rf"<!-- readme-example: {marker} -->\n```python\n(.*?)```",
        page.read_text(encoding="utf-8"), re.S)]
    assert len(found) == 1, f"{len(found)} examples {marker!r} in README.md and docs/"
    return found[0]


def run_block(marker: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", readme_block(marker)], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_every_marked_example_is_tested() -> None:
    markers = {m for page in PAGES
               for m in re.findall(r"<!-- readme-example: (\S+) -->", page.read_text("utf-8"))}
    assert markers == {"tour", "controller", "registry", "recording-readback"}


def test_the_readmes_tour_runs(tmp_path: Path) -> None:
    out = run_block("tour", tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("EpisodeResult(seed=1")


def test_the_recording_readback_example_runs(tmp_path: Path) -> None:
    out = run_block("recording-readback", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "error_m" in out.stdout and "sigma_x_m" in out.stdout
    assert (tmp_path / "evader.rrd").stat().st_size > 0
    assert (tmp_path / "evader_error.png").stat().st_size > 0


def test_the_registry_example_runs(tmp_path: Path) -> None:
    out = run_block("registry", tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("EpisodeResult(seed=0")


def test_the_controller_example_runs(tmp_path: Path) -> None:
    out = run_block("controller", tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() in {"captured", "cleared", "timeout"}
