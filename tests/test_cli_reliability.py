"""The CLI's guarantees on bad input, outputs and run directories (docs/reliability.md):
one clear message naming its source and exit status 2, nothing overwritten without
--force, nothing left half-made. In-process (`cli.main`) where the process boundary does
not matter, so each test pays no interpreter start-up."""

from __future__ import annotations

import json
import os
import socket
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
                          "can never reach or be reached by the evader")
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


def no_nan(text: str) -> list[dict]:
    """Every line of `text` as strict JSON (NaN and Infinity are not JSON)."""
    def reject(constant: str) -> None:
        raise AssertionError(f"{constant} in JSON output")
    return [json.loads(line, parse_constant=reject) for line in text.splitlines()]


@pytest.mark.parametrize(("override", "message"), [
    ("sensor.range_sigma_m=-1", "--set: [sensor] range_sigma_m: expected a number in [0, 100]"),
    ("sensor.bogus=1", "--set: [sensor] bogus: unknown key"),
    ("nosuch.key=1", "--set: [nosuch]: no such table"),
    ("sensor.max_range_m=-inf", "--set: [sensor] max_range_m: expected a number in (0, inf]"),
])
def test_set_errors_name_the_override_not_the_world_file(
        capsys: pytest.CaptureFixture, override: str, message: str) -> None:
    assert main(["run", "small", "--episodes", "1", "--set", override]) == 2
    err = capsys.readouterr().err
    assert err == f"robopursuit run: error: {message}" + err.split(message, 1)[1]
    assert "small.toml" not in err


def test_set_reads_inf_as_the_schema_writes_it(tmp_path: Path,
                                               capsys: pytest.CaptureFixture) -> None:
    assert main(["run", "small", "--episodes", "1", "--json", "--set",
                 "sensor.max_range_m=inf"]) == 0
    no_nan(capsys.readouterr().out)
    out = tmp_path / "run"
    train = ["train", "small", "--episodes", "1", "--no-progress", "--out", str(out),
             "--set", "sensor.max_range_m=inf"]
    assert main(train) == 0
    config = no_nan((out / "config.json").read_text(encoding="utf-8").replace("\n", " "))[0]
    assert config["overrides"] == {"sensor": {"max_range_m": "inf"}}
    assert main([*train[:3], "2", *train[4:], "--resume"]) == 0  # the same override


def test_a_byte_order_mark_is_named(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    world = tmp_path / "bom.toml"
    world.write_bytes(b"\xef\xbb\xbf" + PEN.encode())
    assert main(["run", str(world), "--episodes", "1"]) == 2
    assert f"{world}:1:1: the file starts with a UTF-8 byte-order mark (BOM)" in (
        capsys.readouterr().err)


def test_argument_errors_and_help_read_as_prose(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--episodes", "many"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "argument --episodes: expected a whole number >= 1, got 'many'" in err
    assert "_positive_int" not in err
    with pytest.raises(SystemExit):
        main(["view", "x.rrd", "--web-port", "http"])
    assert "expected a port number in 1..65535, got 'http'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["estimate", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "95 % chi" in help_text and "%%" not in help_text
    assert "--set TABLE.KEY=VALUE" in help_text


def test_calibrate_and_estimate_take_set_and_print_strict_json(
        capsys: pytest.CaptureFixture) -> None:
    assert main(["calibrate", "small", "--episodes", "1", "--set",
                 "sensor.dropout_prob=2"]) == 2
    assert "--set: [sensor] dropout_prob" in capsys.readouterr().err
    assert main(["estimate", "small", "--episodes", "1", "--json", "--estimator", "raw",
                 "--set", "sensor.dropout_prob=1"]) == 0  # nothing is ever measured
    (report,) = no_nan(capsys.readouterr().out)
    assert report["estimator"] == "raw" and report["rmse_seen_m"] is None


def test_evaluate_of_one_episode_prints_strict_json(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    assert main(["train", "small", "--episodes", "1", "--no-progress", "--out", str(out)]) == 0
    assert main(["evaluate", str(out), "--episodes", "1", "--no-progress"]) == 0
    summaries = no_nan(capsys.readouterr().out)
    assert summaries[-1]["score_ci95"] is None  # no interval from one episode: null
    no_nan((out / "evaluation.json").read_text(encoding="utf-8").replace("\n", " "))


def test_an_env_keyword_error_names_the_keyword() -> None:
    import gymnasium as gym

    from robopursuit.world import WorldError

    with pytest.raises(WorldError, match=r"^keyword estimator: \[estimation\] method: "):
        gym.make("robopursuit/PursuerMotion-v0", world="small", estimator="bogus")
    with pytest.raises(WorldError, match=r"^keyword sensor_noise: expected a finite number"):
        gym.make("robopursuit/PursuerMotion-v0", world="small", sensor_noise=-1.0)


def test_view_names_the_port_that_is_taken(tmp_path: Path,
                                           capsys: pytest.CaptureFixture) -> None:
    rrd = tmp_path / "a.rrd"
    assert main(["run", "small", "--episodes", "1", "--record", str(rrd)]) == 0
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["view", str(rrd), "--web", "--web-port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"port {port} (--web-port) on 127.0.0.1 is taken" in err
    assert "Rerun web viewer for" not in err
