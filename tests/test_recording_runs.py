"""Recording `train` and `evaluate`: same results as unrecorded runs, the learners' Q-values
and TD errors in the file, episodes numbered as in the run, every Nth episode, and a
Ctrl-C that leaves both a valid recording and a resumable run."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robopursuit import cli
from robopursuit.experiments import (
    EVAL_SEED_OFFSET,
    default_record_every,
    evaluate_run,
    is_recorded,
    train_config,
    train_run,
)
from robopursuit.recording import Recorder, rerun_command
from robopursuit.simulation import StepRecord
from robopursuit.world import load_world
from tests.test_recording import Store, _subprocess_env

#: Short episodes (at most 50 steps) keep the training runs here quick.
OVERRIDES = {"game": {"time_limit_s": 5.0}}
SET = ["--set", "game.time_limit_s=5.0"]


class SpyRecorder(Recorder):
    """A recorder that also keeps, per logged step, the decisions the file should hold."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.seen: list[tuple[int, tuple]] = []

    def log_step(self, record: StepRecord) -> None:
        super().log_step(record)
        self.seen.append((self.entities._step_base + record.step, record.decisions))


def _world(config):
    return load_world(config["world"]).with_overrides(**config["overrides"])


def test_record_every_picks_first_every_nth_and_last() -> None:
    assert default_record_every(400) == 20 and default_record_every(7) == 1
    assert default_record_every(21) == 2
    picked = [k for k in range(10) if is_recorded(k, 10, 4)]
    assert picked == [0, 4, 8, 9]
    assert [k for k in range(5) if is_recorded(k, 5, 1)] == list(range(5))
    # About RECORDED_EPISODES (20) whatever the length, plus the last.
    for n in (20, 57, 400, 1001):
        every = default_record_every(n)
        count = sum(is_recorded(k, n, every) for k in range(n))
        assert 20 <= count <= 21 and count == math.ceil(n / every) + ((n - 1) % every != 0)


def test_recorded_training_learns_the_same_and_logs_q_values(tmp_path: Path) -> None:
    config = train_config("small", "both", 3, seed=2, overrides=OVERRIDES)
    train_run(config, tmp_path / "plain", progress=False)
    path = tmp_path / "train.rrd"
    with SpyRecorder.open(_world(config), path) as recorder:
        summary = train_run(config, tmp_path / "rec", progress=False, recorder=recorder,
                            record_every=2)
    assert summary["recorded_episodes"] == 2  # episodes 0 and 2 (the last)
    for name in ("metrics.csv", "weights_pursuer.json", "weights_evader.json"):
        assert (tmp_path / "rec" / name).read_text() == (tmp_path / "plain" / name).read_text()

    rows = (tmp_path / "rec" / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    metrics = [dict(zip(header, r.split(","), strict=True)) for r in rows[1:]]
    store = Store(path)
    # Episodes carry their training episode number; their lengths are the run's.
    episodes = store.column("/metrics/score", "episode")
    assert sorted(set(episodes)) == [0, 2]
    assert [episodes.count(k) for k in (0, 2)] == [int(metrics[k]["steps"]) + 1
                                                  for k in (0, 2)]
    events = [t for row in store.column("/log/events", "TextLog:text") for t in row]
    assert any(t.startswith(f"episode 2 starts (seed {2 + 2}; training, pursuer ε =")
               for t in events), events[:3]
    # Every learner's Q-values, TD errors and ε, as they were decided.
    world = _world(config)
    behaviors = world.params["behaviors"]
    steps_of = {}
    for robot in world.robots:
        for b in behaviors[robot.role]:
            assert f"/metrics/q/{robot.name}/{b}" in store.paths
        assert f"/metrics/td_error/{robot.name}" in store.paths
        assert f"/world/robots/{robot.name}/behavior" in store.paths
    for i, robot in enumerate(world.robots):
        # The decisions made: a learner holds one (the same Decision) for several steps.
        made, last = [], None
        for step, d in recorder.seen:
            if d[i] and d[i] is not last:
                made.append((step, d[i]))
            last = d[i]
        steps = [step for step, d in recorder.seen if d[i]]
        assert len(steps) > 2 * len(made) > 0  # held: far fewer decisions than steps
        for b in behaviors[robot.role]:
            entity = f"/metrics/q/{robot.name}/{b}"
            got = dict(zip(store.column(entity, "step"),
                           [v[0] for v in store.column(entity, "Scalars:scalars")], strict=True))
            assert got == pytest.approx({step: d.q[b] for step, d in made})
        steps_of[robot.name] = store.column(entity, "step")
        td = [v[0] for v in store.column(f"/metrics/td_error/{robot.name}", "Scalars:scalars")]
        want = [d.td_error for _, d in made if d.td_error is not None]
        assert len(td) == len(want) > 0 and td == pytest.approx(want)
        eps = store.column(f"/metrics/epsilon/{robot.name}", "Scalars:scalars")
        ep_of_row = dict(zip(store.column("/metrics/score", "step"), episodes, strict=True))
        for step, value in zip(store.column(f"/metrics/epsilon/{robot.name}", "step"), eps,
                               strict=True):
            assert value[0] == pytest.approx(
                float(metrics[ep_of_row[step]][f"{robot.role}_epsilon"]))
        labels = store.column(f"/world/robots/{robot.name}/behavior", "Ellipses2D:labels")
        assert {lab[0] for lab in labels} <= set(behaviors[robot.role])
    assert steps_of  # every robot learns here


def test_recorded_evaluation_gives_the_same_results(tmp_path: Path) -> None:
    config = train_config("small", "pursuers", 1, seed=4, overrides=OVERRIDES)
    run = tmp_path / "r"
    train_run(config, run, progress=False)
    plain = evaluate_run(run, 3, progress=False)
    plain_csv = (run / "evaluation.csv").read_text()
    path = tmp_path / "eval.rrd"
    with Recorder.open(_world(config), path) as recorder:
        recorded = evaluate_run(run, 3, progress=False, recorder=recorder)
    assert (run / "evaluation.csv").read_text() == plain_csv
    assert recorded == {**plain, "recorded_episodes": 3}
    store = Store(path)
    assert sorted(set(store.column("/metrics/score", "episode"))) == [0, 1, 2]
    starts = [t for row in store.column("/log/events", "TextLog:text") for t in row
              if "starts" in t]
    assert starts[1] == f"episode 1 starts (seed {4 + EVAL_SEED_OFFSET + 1}; evaluation, ε = 0)"


def test_cli_train_and_evaluate_record(tmp_path: Path, capsys) -> None:
    run, rec = tmp_path / "run", tmp_path / "train.rrd"
    code = cli.main(["train", "small", "--episodes", "3", "--seed", "1", "--out", str(run),
                     "--no-progress", *SET, "--record", str(rec), "--record-every", "2"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert json.loads(out)["recorded_episodes"] == 2
    assert "recording 2 training episode(s): 0, 2 (--record-every 2" in err
    assert f"recorded {Store(rec).column('/metrics/score', 'step')[-1] + 1} steps of 2 " \
           f"episode(s) to {rec}" in err
    ev = tmp_path / "eval.rrd"
    assert cli.main(["evaluate", str(run), "--episodes", "2", "--no-progress",
                     "--record", str(ev)]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["recorded_episodes"] == 2 and "every evaluation episode" in err
    assert sorted(set(Store(ev).column("/metrics/score", "episode"))) == [0, 1]


def test_cli_refuses_before_it_records(tmp_path: Path, capsys) -> None:
    run, rec = tmp_path / "run", tmp_path / "x.rrd"
    args = ["train", "small", "--episodes", "1", "--out", str(run), "--no-progress", *SET]
    assert cli.main([*args, "--record-every", "3"]) == 2
    assert "--record-every needs --record" in capsys.readouterr().err
    assert cli.main([*args, "--record", str(rec)]) == 0
    rec2 = tmp_path / "again.rrd"
    assert cli.main([*args, "--record", str(rec2)]) == 2  # the run exists: no recording made
    assert "--resume" in capsys.readouterr().err and not rec2.exists()
    # A resumed part would overwrite the interrupted part's recording: refused.
    assert cli.main([*args, "--resume", "--record", str(rec)]) == 2
    assert "give the resumed part a new file name" in capsys.readouterr().err
    assert cli.main(["evaluate", str(tmp_path / "nope"), "--record", str(rec2)]) == 2
    assert "not a training run" in capsys.readouterr().err and not rec2.exists()


def test_ctrl_c_in_a_recorded_training_leaves_a_valid_file_and_a_resumable_run(
        tmp_path: Path) -> None:
    run, path = tmp_path / "run", tmp_path / "interrupted.rrd"
    args = ["small", "--learners", "pursuers", "--seed", "6", "--out", str(run),
            "--no-progress", *SET]
    proc = subprocess.Popen([sys.executable, "-m", "robopursuit.cli", "train", *args,
                             "--episodes", "1000", "--record", str(path), "--record-every", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_subprocess_env(), cwd=Path(__file__).parents[1])
    metrics, checkpoint = run / "metrics.csv", run / "checkpoint.json"
    try:
        # Wait for the third episode's checkpoint (written atomically, after its metrics
        # row: waiting for the row alone raced a Ctrl-C landing between the two).
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            if (checkpoint.exists()
                    and json.loads(checkpoint.read_text())["episodes_done"] >= 3):
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and f"to {path}" in err
    verify = subprocess.run([*rerun_command(), "rrd", "verify", str(path)],
                            capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr
    done = json.loads(checkpoint.read_text())["episodes_done"]
    store = Store(path)
    episodes = np.bincount(store.column("/metrics/score", "episode"))
    assert len(episodes) >= done >= 3  # every finished episode, and what was played of the next
    rows = metrics.read_text().splitlines()[1:]
    assert episodes[:done].tolist() == [int(r.split(",")[4]) + 1 for r in rows[:done]]
    # Resume (a new recording file) and finish: the same metrics as one unrecorded run.
    total = done + 2
    resumed = tmp_path / "resumed.rrd"
    assert cli.main(["train", *args, "--episodes", str(total), "--resume",
                     "--record", str(resumed)]) == 0
    config = train_config("small", "pursuers", total, seed=6, overrides=OVERRIDES)
    train_run(config, tmp_path / "plain", progress=False)
    assert metrics.read_text() == (tmp_path / "plain" / "metrics.csv").read_text()
    assert sorted(set(Store(resumed).column("/metrics/score", "episode"))) == [done, done + 1]


def test_unrecorded_train_and_evaluate_never_import_rerun(tmp_path: Path) -> None:
    run = tmp_path / "run"
    code = ("import sys; from robopursuit import cli; "
            f"assert cli.main(['train', 'small', '--episodes', '1', '--out', {str(run)!r}, "
            "'--no-progress', '--set', 'game.time_limit_s=3']) == 0; "
            f"assert cli.main(['evaluate', {str(run)!r}, '--episodes', '1', "
            "'--no-progress']) == 0; "
            "print('rerun' in sys.modules, 'robopursuit.recording' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=_subprocess_env(), cwd=Path(__file__).parents[1])
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "False False"


@pytest.mark.parametrize("where", ["_log_decisions", "_log_events", "_series"])
def test_a_step_interrupted_inside_the_recorder_is_left_out_whole(tmp_path: Path, where: str
                                                                  ) -> None:
    # Ctrl-C can land anywhere, also half-way through logging a step: the file then
    # holds every complete step and nothing of the broken one.
    config = train_config("small", "pursuers", 2, seed=1, overrides=OVERRIDES)
    path = tmp_path / "broken.rrd"
    recorder = Recorder.open(_world(config), path, flush_every=7)
    entities = recorder.entities  # what is logged per step (`recording.entities`)
    original = getattr(entities, where)
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 20 * (3 if where == "_series" else 1):
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    setattr(entities, where, interrupted)
    with pytest.raises(KeyboardInterrupt), recorder:
        train_run(config, tmp_path / "run", progress=False, recorder=recorder, record_every=1)
    store = Store(path)
    steps = store.column("/metrics/score", "step")
    assert steps == list(range(len(steps))) and len(steps) == recorder.steps_logged > 7
    for entity, cols in store.rows.items():
        assert max(cols["step"]) < len(steps), entity  # nothing of the interrupted step
