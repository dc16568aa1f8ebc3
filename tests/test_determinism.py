"""Same world and seed → the same episode, bit for bit, also in another process."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest

from robopursuit import Simulation, load_world


def episode_digest(world_name: str, seed: int, estimator: str | None = None) -> str:
    """SHA-256 of every step's positions, measurements, beliefs and score."""
    sim = Simulation(load_world(world_name), seed=seed, estimator=estimator)
    rec = sim.reset(seed)
    h = hashlib.sha256()
    while not rec.done:
        rec = sim.step()
        for array in (rec.positions_m, rec.velocities_mps, rec.measurements.range_m,
                      rec.measurements.bearing_rad, rec.measurements.status, rec.beliefs.mean_m,
                      rec.beliefs.cov_m2, rec.moves):
            h.update(array.tobytes())
        h.update(repr(rec.game.score).encode())
    return h.hexdigest()


def test_same_seed_same_episode_in_process() -> None:
    assert episode_digest("small", 11) == episode_digest("small", 11)
    assert episode_digest("small", 11) != episode_digest("small", 12)


@pytest.mark.parametrize("estimator", ["raw", "polar", "ukf", "grid"])
def test_reset_restarts_the_same_episode(estimator: str) -> None:
    """Resetting one simulation to a seed replays that seed's episode, whatever came
    before (no state of an estimator, controller or the physics carries over)."""
    sim = Simulation(load_world("small"), seed=5, estimator=estimator)
    first = sim.run_episode(seed=5)
    sim.run_episode(seed=6)
    assert sim.run_episode(seed=5) == first
    assert Simulation(load_world("small"), seed=0, estimator=estimator).run_episode(5) == first


def test_same_seed_same_episode_in_another_process() -> None:
    code = ("from tests.test_determinism import episode_digest; "
            "print(episode_digest('classic', 3))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300).stdout.strip()
    assert out == episode_digest("classic", 3)


def _step_hash_tool():
    """tools/step_hash.py as a module (it is a script, not part of the package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "tools" / "step_hash.py"
    spec = importlib.util.spec_from_file_location("step_hash", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_step_hash_tool_finds_a_change_and_only_a_change(tmp_path, monkeypatch, capsys) -> None:
    tool = _step_hash_tool()
    before = tmp_path / "before.txt"
    args = ["step_hash.py", "--worlds", "small", "--estimators", "ukf,particle", "--seeds", "3"]
    monkeypatch.setattr(sys, "argv", [*args, "--out", str(before)])
    assert tool.main() == 0
    lines = before.read_text().splitlines()
    assert len(lines) == 6  # 3 controller setups × 2 estimators
    monkeypatch.setattr(sys, "argv", [*args, "--compare", str(before)])
    assert tool.main() == 0  # the same code: the same digests
    assert "all 6 setups the same" in capsys.readouterr().err
    # One setup's digest as if a change had moved it.
    lines[4] = lines[4][:-16] + "0" * 16
    before.write_text("\n".join(lines) + "\n")
    assert tool.main() == 1
    err = capsys.readouterr().err
    assert err.count("differs:") == 1 and lines[4].split()[:3] == err.split()[1:4]
