"""examples/rllib_multiagent_ppo.py end to end on a tiny budget, on a local Ray instance.

RLlib needs torch and packages of its own (dm-tree, lz4, ...), and at ray 2.61 it pins
gymnasium 1.2.2, so it may live in a virtual environment of its own: the test runs the
example with the first of this Python and ``$ROBOPURSUIT_RLLIB_PYTHON`` that imports
``ray.rllib`` and torch, and is skipped, saying so, where neither does.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "examples" / "rllib_multiagent_ppo.py"


@cache
def rllib_python() -> str | None:
    """A Python that imports RLlib and torch, or None."""
    for python in (sys.executable, os.environ.get("ROBOPURSUIT_RLLIB_PYTHON")):
        if python and subprocess.run([python, "-c", "import ray.rllib, torch"],
                                     capture_output=True, timeout=120).returncode == 0:
            return python
    return None


def run_example(*args: str) -> subprocess.CompletedProcess:
    python = rllib_python()
    if python is None:
        pytest.skip("RLlib is not installed here (pip install torch==2.13.0 'ray[rllib]', or "
                    "point ROBOPURSUIT_RLLIB_PYTHON at a Python that has it)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    return subprocess.run([python, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=300, env=env, cwd=ROOT)


def test_multi_agent_ppo_trains_two_policies_on_vectorized_env_runners() -> None:
    out = run_example("--world", "small", "--iterations", "2", "--env-runners", "1",
                      "--envs-per-runner", "2", "--train-batch", "400", "--minibatch", "200",
                      "--epochs", "1", "--max-cycles", "100", "--json")
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["envs_per_runner"] == 2
    rows = result["iterations"]
    assert [r["iteration"] for r in rows] == [1, 2]
    assert rows[1]["env_steps"] >= rows[0]["env_steps"] >= 400
    assert rows[-1]["episodes"] >= 1
    # the pursuers' team reward is the negative of the evader's, summed over its pursuers
    for r in rows:
        assert r["pursuer_return"] is not None and r["evader_return"] is not None
        assert r["pursuer_return"] == pytest.approx(-2 * r["evader_return"], abs=1e-6)


def test_an_address_where_no_cluster_answers_is_refused_promptly() -> None:
    with socket.socket() as s:  # a free local port: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = run_example("--address", f"127.0.0.1:{port}", "--connect-timeout", "2")
    assert out.returncode == 2
    assert "no Ray cluster answers there" in out.stderr
