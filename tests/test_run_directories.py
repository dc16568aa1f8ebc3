"""Run directories are self-contained and honest (docs/reliability.md): `evaluate` and
`train --resume` need only the directory, a resume that would not continue the same run is
refused naming the difference, and learning that goes non-finite stops with the last good
checkpoint intact. Through `cli.main`, in-process."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from robopursuit.cli import main
from robopursuit.world import bundled_worlds

TRAIN = ["train", "--episodes", "2", "--no-progress"]


@pytest.fixture()
def my_world(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """small.toml copied to tmp/w/my.toml, with tmp/w the working directory."""
    here = tmp_path / "w"
    here.mkdir()
    shutil.copy(bundled_worlds()["small"], here / "my.toml")
    monkeypatch.chdir(here)
    return here / "my.toml"


def edit(world: Path) -> None:
    text = world.read_text(encoding="utf-8")
    world.write_text(text.replace("[sensor]", "[sensor]\nrange_sigma_m = 0.9", 1)
                     if "[sensor]" in text else text + "\n[sensor]\nrange_sigma_m = 0.9\n",
                     encoding="utf-8")


def evaluation(run: Path, capsys: pytest.CaptureFixture) -> dict:
    assert main(["evaluate", str(run), "--episodes", "2", "--no-progress", "--force"]) == 0
    summary = json.loads(capsys.readouterr().out)
    del summary["run"]
    return summary


def test_evaluate_needs_only_the_directory(my_world: Path, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture) -> None:
    """A relative world path, then the world file edited and the directory moved to: the
    evaluation is the same, from the world saved in config.json."""
    assert main([*TRAIN, "my.toml", "--out", "run"]) == 0
    capsys.readouterr()
    first = evaluation(my_world.parent / "run", capsys)
    edit(my_world)
    monkeypatch.chdir(tmp_path)
    assert evaluation(tmp_path / "w" / "run", capsys) == first


def test_resume_plays_the_saved_world_whatever_its_file_says_now(
        my_world: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["train", "my.toml", "--episodes", "3", "--no-progress", "--out", "whole"]) == 0
    assert main([*TRAIN, "my.toml", "--out", "part"]) == 0
    config = (my_world.parent / "part" / "config.json").read_text(encoding="utf-8")
    edit(my_world)
    assert main(["train", "my.toml", "--episodes", "3", "--no-progress", "--out", "part",
                 "--resume"]) == 0
    whole, part = (my_world.parent / d / "metrics.csv" for d in ("whole", "part"))
    assert part.read_text(encoding="utf-8") == whole.read_text(encoding="utf-8")
    saved = json.loads((my_world.parent / "part" / "config.json").read_text(encoding="utf-8"))
    assert saved["world_params"] == json.loads(config)["world_params"]
    assert saved["episodes"] == 3


@pytest.fixture()
def run(tmp_path: Path, capsys: pytest.CaptureFixture) -> Path:
    out = tmp_path / "run"
    assert main([*TRAIN, "small", "--out", str(out), "--episodes", "3"]) == 0
    capsys.readouterr()
    return out


def resume(run: Path, *extra: str) -> list[str]:
    return [*TRAIN, "small", "--episodes", "4", "--out", str(run), "--resume", *extra]


@pytest.mark.parametrize(("damage", "message"), [
    ("row", r"metrics.csv: has 2 episode rows, episode 1 missing or out of place, but "
            r"checkpoint.json says 3 episodes are done"),
    ("negative", r"checkpoint.json: not a checkpoint of this run: episodes_done = -3 is not "
                 r"a number of episodes"),
])
def test_metrics_and_checkpoint_are_checked_against_each_other(
        run: Path, capsys: pytest.CaptureFixture, damage: str, message: str) -> None:
    metrics = run / "metrics.csv"
    before = metrics.read_text(encoding="utf-8")
    if damage == "row":
        lines = before.splitlines(keepends=True)
        metrics.write_text("".join(lines[:2] + lines[3:]), encoding="utf-8")
    else:
        ck = json.loads((run / "checkpoint.json").read_text(encoding="utf-8"))
        ck["episodes_done"] = -3
        (run / "checkpoint.json").write_text(json.dumps(ck), encoding="utf-8")
    damaged = metrics.read_text(encoding="utf-8")
    assert main(resume(run)) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and err.count("\n") == 1
    assert metrics.read_text(encoding="utf-8") == damaged  # nothing truncated


def test_fewer_episodes_than_done_and_a_changed_option_are_refused_by_name(
        run: Path, capsys: pytest.CaptureFixture) -> None:
    args = resume(run)
    args[args.index("4")] = "2"
    assert main(args) == 2
    assert "--episodes 2 is below the 3 episodes this run has done; give --episodes 3 or " \
           "more" in capsys.readouterr().err
    assert main(resume(run, "--set", "learning.gamma=0.9")) == 2
    assert "cannot resume: overrides was {}, now {'learning': {'gamma': 0.9}}" in (
        capsys.readouterr().err)
    args = resume(run)
    args[args.index("4")] = "3"  # as many as done: nothing to play, an honest summary
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["mean_score_last"] is not None


def test_learning_that_diverges_stops_naming_the_settings_and_keeps_the_checkpoint(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    assert main([*TRAIN, "small", "--episodes", "10", "--out", str(out), "--set",
                 "learning.reward_scale=1e6", "--set", "learning.alpha=10", "--set",
                 "learning.normalized_step=false"]) == 2
    err = capsys.readouterr().err
    assert "learning diverged in episode" in err and "learning.alpha = 10" in err
    assert "learning.reward_scale = 1e+06" in err and "still holds the last good state" in err
    assert "Traceback" not in err and "RuntimeWarning" not in err
    ck = json.loads((out / "checkpoint.json").read_text(encoding="utf-8"),
                    parse_constant=lambda c: pytest.fail(f"{c} in checkpoint.json"))
    assert 0 < ck["episodes_done"] < 10
    assert len((out / "metrics.csv").read_text(encoding="utf-8").splitlines()) == (
        1 + ck["episodes_done"])


@pytest.mark.parametrize(("value", "message"), [
    ("NaN", "theta holds NaN, infinite or null values"), ("Infinity", "theta holds NaN"),
    ("null", "theta holds NaN, infinite or null"), ('"a"', "theta is not a table of numbers"),
])
def test_weights_with_non_finite_values_are_one_clear_error(
        run: Path, capsys: pytest.CaptureFixture, value: str, message: str) -> None:
    path = run / "weights_pursuer.json"
    text = path.read_text(encoding="utf-8")
    start = text.index('"theta": [') + len('"theta": [')
    start = text.index("[", start) + 1
    path.write_text(text[:start] + value + ", " + text[start:].split(",", 1)[1],
                    encoding="utf-8")
    assert main(["evaluate", str(run), "--episodes", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"{path}: malformed weights ({message}" in err and "Traceback" not in err


def test_a_run_saved_before_worlds_were_stored_still_loads_or_says_why(
        run: Path, capsys: pytest.CaptureFixture) -> None:
    config_path = run / "config.json"
    config = json.loads(config_path.read_text(encoding="utf-8"))
    del config["world_params"]["arena"]["map"]  # as config.json was written until now
    config_path.write_text(json.dumps(config), encoding="utf-8")
    assert main(["evaluate", str(run), "--episodes", "1", "--no-progress"]) == 0
    capsys.readouterr()
    config["world"] = "gone/my.toml"
    config_path.write_text(json.dumps(config), encoding="utf-8")
    assert main(["evaluate", str(run), "--episodes", "1", "--no-progress", "--force"]) == 2
    assert "cannot rebuild the run's world (this run predates" in capsys.readouterr().err
