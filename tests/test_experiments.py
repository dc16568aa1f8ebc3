"""Training runs, evaluation and experiments: resume gives the same metrics as an
uninterrupted run, jobs are deterministic and picklable, and the CLI runs a tiny
experiment end to end."""

from __future__ import annotations

import json
import pickle
import signal
import subprocess
import sys
import time

import pytest

from robopursuit.experiments import (
    EVAL_SEED_OFFSET,
    ExperimentError,
    evaluate_run,
    job_config,
    run_job,
    train_config,
    train_run,
)
from robopursuit.stats import mean_ci

CLI = [sys.executable, "-m", "robopursuit.cli"]


def _stop_at(episode: int):
    def hook(k: int) -> None:
        if k == episode:
            raise KeyboardInterrupt
    return hook


@pytest.mark.parametrize("every", [1, 2])
def test_resume_after_interruption_gives_the_same_metrics(tmp_path, every) -> None:
    config = train_config("small", "both", 6, seed=3)
    full = tmp_path / "full"
    train_run(config, full, progress=False, checkpoint_every=every)
    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        # Interrupted after episode 3's metrics row, before its checkpoint.
        train_run(config, part, progress=False, checkpoint_every=every, on_episode=_stop_at(3))
    assert len((part / "metrics.csv").read_text().splitlines()) == 1 + 4
    train_run(config, part, resume=True, progress=False, checkpoint_every=every)
    assert (part / "metrics.csv").read_text() == (full / "metrics.csv").read_text()
    for role in ("pursuer", "evader"):
        a = json.loads((full / f"weights_{role}.json").read_text())
        b = json.loads((part / f"weights_{role}.json").read_text())
        assert a == b


def test_a_run_directory_is_not_overwritten(tmp_path) -> None:
    config = train_config("small", "pursuers", 1, seed=0)
    train_run(config, tmp_path / "r", progress=False)
    with pytest.raises(ExperimentError, match="--resume"):
        train_run(config, tmp_path / "r", progress=False)
    other = train_config("small", "evader", 1, seed=0)
    with pytest.raises(ExperimentError, match="cannot resume: learners"):
        train_run(other, tmp_path / "r", resume=True, progress=False)


def test_cli_resume_after_a_kill(tmp_path) -> None:
    episodes = "14"
    full, part = tmp_path / "full", tmp_path / "part"
    args = ["train", "small", "--learners", "pursuers", "--episodes", episodes, "--seed", "5",
            "--no-progress"]
    done = subprocess.run([*CLI, *args, "--out", str(full)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    proc = subprocess.Popen([*CLI, *args, "--out", str(part)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    metrics = part / "metrics.csv"
    while proc.poll() is None:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 4:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.05)
    proc.wait(timeout=60)
    resumed = subprocess.run([*CLI, *args, "--out", str(part), "--resume"],
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert metrics.read_text() == (full / "metrics.csv").read_text()


def test_evaluate_uses_held_out_seeds(tmp_path) -> None:
    config = train_config("small", "pursuers", 2, seed=4)
    train_run(config, tmp_path / "r", progress=False)
    summary = evaluate_run(tmp_path / "r", 3, progress=False)
    assert summary["episodes"] == 3 and 0.0 <= summary["capture_rate"] <= 1.0
    rows = (tmp_path / "r" / "evaluation.csv").read_text().splitlines()
    seeds = [int(line.split(",")[0]) for line in rows[1:]]
    assert seeds == [4 + EVAL_SEED_OFFSET + k for k in range(3)]
    with pytest.raises(ExperimentError, match="not a training run"):
        evaluate_run(tmp_path, 1, progress=False)


def test_run_job_is_picklable_and_deterministic() -> None:
    config = job_config("learned", "small", pursuers="learning", evader="greedy",
                        train_episodes=2, eval_episodes=2)
    pickle.loads(pickle.dumps((run_job, config)))
    a, b = run_job(config, 1), run_job(config, 1)
    assert a["eval"] == b["eval"] and a["train"] == b["train"] and a["weights"] == b["weights"]
    assert [e["seed"] for e in a["eval"]["learned"]] == [2_000_000 + EVAL_SEED_OFFSET + k
                                                         for k in range(2)]
    fixed = run_job(job_config("chase", "small", pursuers="behavior:chase"), 1)
    assert fixed["train"] == [] and len(fixed["eval"]["chase"]) == 20


def test_tiny_experiment_through_the_cli(tmp_path) -> None:
    out = tmp_path / "exp"
    done = subprocess.run([*CLI, "experiment", "phase2", "small", "--seeds", "2",
                           "--episodes", "2", "--eval-episodes", "2", "--workers", "2",
                           "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    labels = set(summary["rows"])
    assert {"learned", "random", "directional", "omniscient", "behavior:chase",
            "behavior:uniform"} <= labels
    assert all(r["seeds"] == 2 and r["episodes"] == 4 for r in summary["rows"].values())
    assert set(summary["welch"]["learned"]) == labels - {"learned"}
    table = (out / "results.md").read_text()
    assert "| directional |" in table and "95 % CI over 2 seeds" in table
    assert (out / "learning_curve_learned.png").stat().st_size > 1000
    assert (out / "jobs" / "learned__0" / "metrics.csv").exists()
    ablation = subprocess.run([*CLI, "experiment", "ablation", "small", "--seeds", "2",
                               "--episodes", "4", "--eval-episodes", "1", "--out",
                               str(tmp_path / "abl"), "--no-progress"],
                              capture_output=True, text=True, timeout=600)
    assert ablation.returncode == 0, ablation.stderr
    assert '"grid ×4"' in ablation.stdout
    assert "| `grid` |" in (tmp_path / "abl" / "results.md").read_text()
    assert (tmp_path / "abl" / "learning_curves_ablation.png").stat().st_size > 1000
    bad = subprocess.run([*CLI, "experiment", "phase2", "small", "--set", "learning.gamma=7",
                          "--out", str(tmp_path / "bad"), "--no-progress"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "gamma" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "bad").exists()


def _reject(constant: str) -> None:
    raise AssertionError(f"{constant} in JSON output")


def test_experiment_out_is_checked_first_and_its_outputs_are_valid(tmp_path) -> None:
    a_file = tmp_path / "file"
    a_file.write_text("x")
    tiny = ["experiment", "phase2", "small", "--seeds", "1", "--episodes", "1",
            "--eval-episodes", "1", "--workers", "1", "--no-progress"]
    for out in (a_file, a_file / "sub"):
        bad = subprocess.run([*CLI, *tiny, "--out", str(out)], capture_output=True, text=True,
                             timeout=120)
        assert bad.returncode == 2 and "--out" in bad.stderr, bad.stderr
        assert "Traceback" not in bad.stderr
    out = tmp_path / "one-seed"
    done = subprocess.run([*CLI, *tiny, "--out", str(out)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text(), parse_constant=_reject)
    assert all(r["score_ci95_seeds"] is None for r in summary["rows"].values())
    assert "nan" not in (out / "results.md").read_text()
    again = subprocess.run([*CLI, *tiny, "--out", str(out)], capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 2 and "--force" in again.stderr
    forced = subprocess.run([*CLI, *tiny, "--out", str(out), "--force"], capture_output=True,
                            text=True, timeout=300)
    assert forced.returncode == 0, forced.stderr


def _files(root) -> dict[str, bytes]:
    """Every file under `root` but the request, with wall times taken out."""
    files = {}
    for path in sorted(root.rglob("*")):
        name = str(path.relative_to(root))
        if path.is_dir() or name == "experiment.json":
            continue
        data = path.read_bytes()
        if path.suffix == ".json":
            obj = json.loads(data)
            for key in ("wall_s", "training_wall_s", "workers"):
                obj.pop(key, None)
            data = json.dumps(obj).encode()
        elif path.suffix == ".md":
            data = b"\n".join(line for line in data.splitlines()
                              if b"wall time" not in line and b"Whole experiment" not in line)
        files[name] = data
    return files


def test_ray_backend_writes_the_files_of_the_local_pool(tmp_path) -> None:
    pytest.importorskip("ray", reason='Ray is an optional extra: pip install "robopursuit[ray]"')
    args = ["experiment", "phase2", "small", "--seeds", "2", "--episodes", "1",
            "--eval-episodes", "1", "--out", "exp", "--no-progress"]
    for where, extra in (("local", []), ("ray", ["--backend", "ray"])):
        (tmp_path / where).mkdir()
        done = subprocess.run([*CLI, *args, *extra], capture_output=True, text=True,
                              timeout=600, cwd=tmp_path / where)
        assert done.returncode == 0, done.stderr
    local, ray = _files(tmp_path / "local" / "exp"), _files(tmp_path / "ray" / "exp")
    assert "learning_curve_learned.png" in local and "jobs/learned__1/metrics.csv" in local
    assert local == ray


def _evaluated(name: str, seed: int, scores: list[float], first_episode: int = 0) -> dict:
    """A job result as `summarize_experiment` reads it (only what it reads)."""
    eps = [{"seed": 1000 * seed + first_episode + k, "score": s, "captured": True,
            "time_s": 10.0, "outcome": "captured", "steps": 100, "pellets_eaten": 0,
            "pellets_total": 1} for k, s in enumerate(scores)]
    return {"name": name, "seed": seed, "train": [], "wall_s": 1.0, "eval": {name: eps}}


def test_the_paired_difference_is_taken_seed_by_seed_on_the_same_episodes() -> None:
    from robopursuit.experiments.report import results_markdown, summarize_experiment

    learned = [_evaluated("learned", s, [-10.0 - s, -12.0 - s]) for s in range(3)]
    fixed = [_evaluated("fixed", s, [-8.0 - 2 * s, -9.0 - 2 * s]) for s in range(3)]
    other = [_evaluated("elsewhere", s, [-8.0 * s, -9.0], first_episode=50) for s in range(3)]
    summary = summarize_experiment("phase2", "small", learned + fixed + other, [], 1.0, 1)
    test = summary["welch"]["learned"]["fixed"]
    # seed s: learned −11 − s, fixed −8.5 − 2 s: differences −2.5, −1.5, −0.5
    assert test["paired_seeds"] == 3 and test["paired_difference"] == pytest.approx(-1.5)
    assert test["paired_ci95"] == pytest.approx(mean_ci([-2.5, -1.5, -0.5]).half_width)
    # other episodes: nothing to pair
    assert summary["welch"]["learned"]["elsewhere"]["p_paired"] is None
    table = results_markdown(summary)
    assert "| fixed |" in table and "| -1.5 ± 2.5 |" in table
