"""The CLI's guarantees on bad input, outputs and run directories (README "Reliability"):
one clear message naming its source and exit status 2, nothing overwritten without
--force, nothing left half-made. In-process (`cli.main`) where the process boundary does
not matter, so each test pays no interpreter start-up."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from robopursuit.cli import main

PEN = '''
[arena]
map = """
%%%%%%%%%
%P..G% G%
%%%%%%%%%
"""
'''


def test_a_world_warning_is_one_line_naming_the_command(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    world = tmp_path / "pen.toml"
    world.write_text(PEN, encoding="utf-8")
    assert main(["run", str(world), "--episodes", "1", "--json"]) == 0
    err = capsys.readouterr().err
    assert err.startswith(f"robopursuit run: warning: {world}: [pursuers] starts: pursuer_1 "
                          "can never reach the evader")
    assert "warnings.warn" not in err and len(err.strip().splitlines()) == 1


def test_run_refuses_to_overwrite_a_recording_unless_forced(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture) -> None:
    rrd = tmp_path / "a.rrd"
    rrd.write_bytes(b"keep me")
    assert main(["run", "small", "--episodes", "1", "--record", str(rrd)]) == 2
    err = capsys.readouterr().err
    assert f"--record: {rrd} exists; add --force" in err and rrd.read_bytes() == b"keep me"
    assert main(["run", "small", "--episodes", "1", "--record", str(rrd), "--force"]) == 0
    assert rrd.read_bytes() != b"keep me"


@pytest.mark.parametrize("command", [["run", "small", "--episodes", "1"],
                                     ["train", "small", "--episodes", "1", "--no-progress"]])
def test_an_unwritable_recording_is_one_message_before_any_work(
        tmp_path: Path, capsys: pytest.CaptureFixture, command: list[str]) -> None:
    out = tmp_path / "run"
    args = [*command, "--record", "/proc/robopursuit-test.rrd"]
    if command[0] == "train":
        args += ["--out", str(out)]
    assert main(args) == 2
    captured = capsys.readouterr()
    assert "/proc/robopursuit-test.rrd: cannot be written" in captured.err
    assert "episode" not in captured.out
    assert not out.exists()  # the run directory made for it is gone again: nothing in it


def test_train_out_that_is_a_file_or_unwritable_is_one_message(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine", encoding="utf-8")
    train = ["train", "small", "--episodes", "1", "--no-progress", "--out"]
    assert main([*train, str(a_file)]) == 2
    assert f"--out {a_file}: is a file, not a run directory" in capsys.readouterr().err
    assert main([*train, "/proc/robopursuit-test/run"]) == 2
    assert "/proc/robopursuit-test/run: cannot write the run directory" in (
        capsys.readouterr().err)


def test_train_and_evaluate_refuse_to_replace_results_unless_forced(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    train = ["train", "small", "--episodes", "2", "--no-progress", "--out", str(out)]
    assert main(train) == 0
    metrics = (out / "metrics.csv").read_text(encoding="utf-8")
    assert main(train) == 2
    assert "already holds a run; use --resume to continue it, --force to replace it" in (
        capsys.readouterr().err)
    assert main([*train[:3], "1", *train[4:], "--force"]) == 0
    replaced = (out / "metrics.csv").read_text(encoding="utf-8").splitlines()
    assert len(replaced) == 2 and replaced[1] == metrics.splitlines()[1]  # header + 1 row
    assert main([*train, "--resume", "--force"]) == 2
    assert "choose one" in capsys.readouterr().err

    evaluate = ["evaluate", str(out), "--episodes", "1", "--no-progress"]
    assert main(evaluate) == 0
    first = (out / "evaluation.json").read_text(encoding="utf-8")
    assert main(evaluate) == 2
    assert "already holds an evaluation (evaluation.json, evaluation.csv); add --force" in (
        capsys.readouterr().err)
    assert main([*evaluate, "--force"]) == 0
    assert (out / "evaluation.json").read_text(encoding="utf-8") == first


def test_run_directory_files_share_one_group_readable_mode(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        out = tmp_path / "run"
        assert main(["train", "small", "--episodes", "1", "--no-progress", "--out",
                     str(out)]) == 0
        assert main(["evaluate", str(out), "--episodes", "1", "--no-progress"]) == 0
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in out.iterdir()}
    assert set(modes) >= {"config.json", "metrics.csv", "checkpoint.json",
                          "weights_pursuer.json", "evaluation.json", "evaluation.csv"}
    assert set(modes.values()) == {0o644}, modes  # mkstemp's 0600 was mixed in before
