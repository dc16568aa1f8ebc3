"""tools/train_batched_ppo.py end to end on a tiny budget (skipped without Stable-Baselines3)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3", reason="Stable-Baselines3 is an optional extra "
                    "(pip install torch==2.13.0 && pip install stable-baselines3)")

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "train_batched_ppo.py"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=300)


def test_trains_on_the_batched_env_writes_its_curve_and_compares_paired(tmp_path) -> None:
    out = run("--world", "small", "--steps", "1024", "--envs", "8", "--n-steps", "64",
              "--batch-size", "256", "--epochs", "1", "--seeds", "2", "--eval-episodes", "2",
              "--linearq-episodes", "2", "--out", str(tmp_path), "--json")
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout)
    assert result["training"]["timesteps"] == 1024 and not result["training"]["interrupted"]
    assert result["vectorization_mode"] == "vector_entry_point"
    run_dir = Path(result["run_dir"])
    assert (run_dir / "model.zip").is_file()
    assert json.loads((run_dir / "results.json").read_text())["results"] == result["results"]
    with (run_dir / "learning_curve.csv").open() as f:
        curve = list(csv.DictReader(f))
    assert [int(r["timesteps"]) for r in curve] == [512, 1024]  # one row per rollout
    teams = [r["team"] for r in result["results"]]
    assert teams[:2] == ["PPO pursuer_0", "PPO on every pursuer"]
    assert "all flank" in teams and "scared: retreat, else flank" in teams
    assert teams[-1] == "learned behaviors (LinearQ, 2 episodes)"
    for row in result["results"]:
        assert row["episodes"] == 4 and len(row["seed_means"]) == 2
        assert 0.0 <= row["capture_rate"] <= 1.0
        assert ("vs_ppo" in row) == (row["team"] != "PPO pursuer_0")


def test_a_team_or_world_that_does_not_exist_exits_2_before_training(tmp_path) -> None:
    out = run("--teams", "nobody", "--out", str(tmp_path))
    assert out.returncode == 2 and "no fixed team 'nobody'" in out.stderr
    out = run("--world", "nowhere", "--out", str(tmp_path))
    assert out.returncode == 2 and "nowhere" in out.stderr
    assert not any(tmp_path.iterdir())
