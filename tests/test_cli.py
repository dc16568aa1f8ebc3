"""`robopursuit` run end to end, as a user runs it.

The commands run in this process (`cli.main` with the arguments a user types; output,
exit status and files are what a user sees); `test_python_dash_m_and_a_closed_pipe` and
tests/test_interrupts.py start real processes where the process itself matters.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import Robopursuit


def test_run_prints_episodes_and_a_summary(tmp_path: Path, robopursuit: Robopursuit) -> None:
    proc = robopursuit("run", "small", "--episodes", "3", "--seed", "4", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4
    for k, line in enumerate(lines[:3]):
        assert line.split()[:4] == ["episode", str(k + 1), "seed", str(4 + k)]
        assert any(o in line for o in ("captured", "cleared", "timeout"))
    assert "score" in lines[3] and "95% CI" in lines[3] and "capture rate" in lines[3]


def test_run_json_is_one_object_per_episode_then_a_summary(tmp_path: Path,
                                                          robopursuit: Robopursuit) -> None:
    proc = robopursuit("run", "small", "--episodes", "4", "--seed", "7", "--pursuers",
                       "directional", "--evader", "greedy", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    objects = [json.loads(line) for line in proc.stdout.splitlines()]
    episodes, summary = objects[:-1], objects[-1]
    assert [e["seed"] for e in episodes] == [7, 8, 9, 10]
    assert all(e["type"] == "episode" for e in episodes) and summary["type"] == "summary"
    scores = [e["score"] for e in episodes]
    assert summary["score_mean"] == pytest.approx(sum(scores) / 4)
    captured = [e for e in episodes if e["outcome"] == "captured"]
    assert summary["capture_rate"] == len(captured) / 4
    if captured:
        assert summary["time_to_capture_s"] == pytest.approx(
            sum(e["time_s"] for e in captured) / len(captured))
    # The same command gives the same numbers.
    again = robopursuit("run", "small", "--episodes", "4", "--seed", "7", "--json", cwd=tmp_path)
    assert again.stdout == proc.stdout


def test_run_accepts_a_path_and_the_default_world(tmp_path: Path,
                                                  robopursuit: Robopursuit) -> None:
    world = Path(__file__).resolve().parent.parent / "worlds" / "small.toml"
    assert robopursuit("run", str(world), "--episodes", "1").returncode == 0
    proc = robopursuit("run", "--episodes", "1", "--json", cwd=tmp_path)
    assert proc.returncode == 0 and json.loads(proc.stdout.splitlines()[-1])["episodes"] == 1


def test_worlds_lists_every_bundled_world(robopursuit: Robopursuit) -> None:
    proc = robopursuit("worlds")
    names = [line.split()[0] for line in proc.stdout.splitlines()]
    assert {"classic", "small", "open", "corridors"} <= set(names)
    schema = robopursuit("worlds", "--schema").stdout
    assert "| `[sensor]` | `range_sigma_m` |" in schema


def test_run_set_overrides_a_world_parameter(tmp_path: Path, robopursuit: Robopursuit) -> None:
    short = robopursuit("run", "small", "--episodes", "3", "--json", "--set",
                        "game.time_limit_s=3", cwd=tmp_path)
    assert short.returncode == 0, short.stderr
    episodes = [json.loads(line) for line in short.stdout.splitlines()][:-1]
    assert all(e["time_s"] <= 3.0 + 1e-9 for e in episodes)
    bad = robopursuit("run", "small", "--set", "sensor.range_sigma_m=-1", cwd=tmp_path)
    assert bad.returncode == 2 and "range_sigma_m" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_python_dash_m_and_a_closed_pipe(tmp_path: Path) -> None:
    """`python -m robopursuit` is the CLI; a reader that stops early (`| head -1`) ends
    the command quietly, without a traceback."""
    proc = subprocess.run([sys.executable, "-m", "robopursuit", "worlds"], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0 and "classic" in proc.stdout
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line: every write fails
    try:
        closed = subprocess.run([sys.executable, "-m", "robopursuit", "worlds", "--schema"],
                                stdout=write_end, stderr=subprocess.PIPE, text=True,
                                timeout=120, cwd=tmp_path)
    finally:
        os.close(write_end)
    assert closed.returncode == 141, closed.stderr  # 128 + SIGPIPE, as a shell reports it
    assert closed.stderr == ""


@pytest.mark.parametrize("args", [["run", "--pursuers", "clever"], ["run", "--episodes", "0"],
                                  ["run", "no_such_world"], ["launch"]])
def test_bad_arguments_exit_2_without_traceback(args: list[str],
                                               robopursuit: Robopursuit) -> None:
    proc = robopursuit(*args)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.strip()


def test_json_stays_strict_json_for_a_single_episode(tmp_path: Path,
                                                     robopursuit: Robopursuit) -> None:
    """One episode has no confidence interval: null, never NaN (which is not JSON)."""
    proc = robopursuit("run", "small", "--episodes", "1", "--json", cwd=tmp_path)

    def reject(constant: str) -> None:
        raise AssertionError(f"{constant} in JSON output")

    summary = [json.loads(line, parse_constant=reject) for line in proc.stdout.splitlines()][-1]
    assert summary["score_ci95"] is None
