"""Every scenario script in examples/ runs, as the README and docs/python.md show it."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from robopursuit.cli import main

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
#: The README and the documentation pages, where the examples are shown.
README = "\n".join(p.read_text(encoding="utf-8") for p in
                   [EXAMPLES.parent / "README.md", *(EXAMPLES.parent / "docs").glob("*.md")])
#: Every page under docs/ (drafts included): where a user reads about the examples.
DOCS = [README, *(p.read_text(encoding="utf-8")
                  for p in sorted((EXAMPLES.parent / "docs").rglob("*.md")))]


@pytest.fixture(autouse=True)
def scratch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A scratch cwd; what a scenario puts on sys.path is undone after."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    return tmp_path


def run_json(capsys: pytest.CaptureFixture, *args: str) -> list[dict]:
    code = main(["run", *args, "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return [json.loads(line) for line in out.out.splitlines()]


def test_every_example_is_in_the_readme_and_tested() -> None:
    tested = {"hand_written.py", "ambush.py", "learned_pursuers.py"}
    # tested in tests/test_examples_rllib.py (it needs RLlib) and documented in docs/
    elsewhere = {"rllib_multiagent_ppo.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested | elsewhere
    for name in tested:
        assert f"examples/{name}" in README
    for name in elsewhere:
        assert any(f"examples/{name}" in text for text in DOCS), name


def test_the_hand_written_evader(capsys: pytest.CaptureFixture) -> None:
    lines = run_json(capsys, str(EXAMPLES / "hand_written.py"), "--episodes", "1")
    assert lines[-1]["episodes"] == 1 and lines[0]["pellets_eaten"] > 0


def test_the_ambush(capsys: pytest.CaptureFixture) -> None:
    lines = run_json(capsys, str(EXAMPLES / "ambush.py"), "--episodes", "1",
                     "--set", "game.time_limit_s=20")
    assert lines[-1]["episodes"] == 1
    lines = run_json(capsys, str(EXAMPLES / "ambush.py"), "--episodes", "1",
                     "--estimator", "particle", "--set", "game.time_limit_s=10")
    assert lines[-1]["episodes"] == 1


def test_learned_pursuers_from_a_run_directory(tmp_path: Path, capsys: pytest.CaptureFixture,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    assert main(["train", "small", "--episodes", "2", "--out", "tiny", "--no-progress"]) == 0
    capsys.readouterr()
    monkeypatch.setenv("ROBOPURSUIT_RUN", str(tmp_path / "tiny"))
    lines = run_json(capsys, str(EXAMPLES / "learned_pursuers.py"), "--episodes", "1")
    assert lines[-1]["episodes"] == 1
    monkeypatch.setenv("ROBOPURSUIT_RUN", str(tmp_path / "none"))
    assert main(["run", str(EXAMPLES / "learned_pursuers.py")]) == 2
    assert "no training run at" in capsys.readouterr().err
