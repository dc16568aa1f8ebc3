"""tools/train_sb3.py end to end, on a tiny budget (skipped without Stable-Baselines3)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3", reason="Stable-Baselines3 is an optional extra "
                    "(pip install torch==2.13.0 && pip install stable-baselines3)")

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "train_sb3.py"


def test_train_sb3_trains_evaluates_and_compares(tmp_path) -> None:
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--world", "small", "--algo", "dqn", "--timesteps", "300",
         "--eval-episodes", "3", "--linearq-episodes", "2", "--json", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300, check=True)
    result = json.loads(out.stdout)
    names = [r["controller"] for r in result["results"]]
    assert names[0].startswith("directional") and names[1].startswith("LinearQ")
    assert names[2] == "SB3 DQN (300 steps)"
    for row in result["results"]:
        assert row["episodes"] == len(row["scores"]) == 3
        assert 0.0 <= row["capture_rate"] <= 1.0 and row["mean_steps"] > 0
    run = Path(result["run_dir"])
    assert (run / "model.zip").is_file()
    assert json.loads((run / "results.json").read_text())["results"] == result["results"]


def test_train_sb3_rejects_a_bad_world() -> None:
    out = subprocess.run([sys.executable, str(SCRIPT), "--world", "nowhere", "--timesteps", "1"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2
    assert "bundled worlds are" in out.stderr


PETTINGZOO_SCRIPT = SCRIPT.parent / "train_pettingzoo_sb3.py"


def test_the_pettingzoo_supersuit_ppo_path_trains_and_evaluates() -> None:
    pytest.importorskip("supersuit")
    out = subprocess.run(
        [sys.executable, str(PETTINGZOO_SCRIPT), "--world", "small", "--timesteps", "300",
         "--copies", "2", "--eval-episodes", "2", "--json"],
        capture_output=True, text=True, timeout=300, check=True)
    result = json.loads(out.stdout)
    assert len(result["results"]) == 6
    for name, row in result["results"].items():
        assert len(row["scores"]) == 2 and 0.0 <= row["capture_rate"] <= 1.0, name
        side = "evader" if name.startswith("evader") else "pursuer"
        assert any(b.startswith(side) for b in row["behaviors"]), name
