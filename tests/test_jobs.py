"""The job runner: the same results in job order from every backend, finished jobs not run
again, a failing job named, Ctrl-C held through clean-up, results folders checked before
any work, and Ray's bad input as one clear error."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from robopursuit.experiments import job_config, portable_config, run_job
from robopursuit.jobs import (
    RAY_CONNECT_TIMEOUT_S,
    BackendError,
    Job,
    JobError,
    OutputError,
    ResultStore,
    check_address,
    deferred_interrupts,
    normalized,
    results_folder,
    run_jobs,
)
from robopursuit.world import bundled_worlds


def record_call(config: dict, seed: int) -> dict:
    """A job that leaves one file per call in ``config["calls"]`` and returns its inputs."""
    Path(config["calls"], f"{seed}-{time.time_ns()}").touch()
    if config.get("fail_seed") == seed:
        raise ValueError(f"seed {seed} is bad")
    return {"seed": seed, "pair": (seed, seed / 10)}


def jobs_for(calls: Path, n: int, **extra: object) -> list[Job]:
    calls.mkdir(exist_ok=True)
    return [Job(f"j{s}", {"calls": str(calls), **extra}, s) for s in range(n)]


def live_children() -> set[int]:
    """This process's live descendants, but multiprocessing's resource tracker (started
    with the first pool, it lives as long as this process, as it does in the CLI)."""
    alive = set()
    for p in psutil.Process().children(recursive=True):
        try:
            if p.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(
                    p.cmdline()):
                alive.add(p.pid)
        except psutil.NoSuchProcess:
            pass
    return alive


def test_every_backend_gives_the_results_in_job_order(tmp_path: Path) -> None:
    jobs = jobs_for(tmp_path / "calls", 5)
    before = live_children()
    serial = run_jobs(jobs, record_call, workers=1, progress=False)
    pooled = run_jobs(jobs, record_call, workers=2, progress=False)
    assert serial == pooled == [{"seed": s, "pair": [s, s / 10]} for s in range(5)]
    assert live_children() <= before  # the pool's workers are gone


def test_finished_jobs_are_not_run_again(tmp_path: Path) -> None:
    calls = tmp_path / "calls"
    jobs = jobs_for(calls, 4)
    store = ResultStore(tmp_path / "jobs")
    # (in this process: what is skipped does not depend on the backend)
    run_jobs(jobs[:2], record_call, workers=1, store=store, progress=False)
    assert json.loads(store.path("j1").read_text()) == {"seed": 1, "pair": [1, 0.1]}
    resumed = run_jobs(jobs, record_call, workers=1, store=store, progress=False)
    assert sorted(p.name.split("-")[0] for p in calls.iterdir()) == ["0", "1", "2", "3"]
    assert resumed == [normalized(record_call(j.config, j.seed)) for j in jobs]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_job_is_one_error_naming_it(tmp_path: Path, workers: int) -> None:
    before = live_children()
    with pytest.raises(JobError, match=r"job j2 \(seed 2\) failed: ValueError: seed 2 is bad"):
        run_jobs(jobs_for(tmp_path / "calls", 4, fail_seed=2), record_call, workers=workers,
                 progress=False)
    assert live_children() <= before


def test_ctrl_c_is_held_until_the_clean_up_is_done() -> None:
    steps = []
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt), deferred_interrupts():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.1)
        steps.append("clean-up finished")
    assert steps == ["clean-up finished"]
    assert signal.getsignal(signal.SIGINT) is before


def test_results_folder_is_checked_before_any_work(tmp_path: Path) -> None:
    request = {"seeds": 2, "command": "a"}
    kw = {"request_file": "run.json", "same": ("seeds",)}
    a_file = tmp_path / "file"
    a_file.write_text("x")
    with pytest.raises(OutputError, match="is a file"), results_folder(a_file, request, **kw):
        pass
    with pytest.raises(OutputError, match="cannot write there"), \
            results_folder(a_file / "sub", request, **kw):
        pass
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="not a results folder"), \
            results_folder(other, request, force=True, **kw):
        pass
    assert (other / "notes.txt").exists()
    out = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError), results_folder(out, request, **kw):
        raise RuntimeError("failed before any job finished")
    assert not (tmp_path / "new").exists()  # nothing empty is left behind
    with results_folder(out, request, **kw) as store:
        store.save("j0", {"done": True})
    with pytest.raises(OutputError, match="--force"), results_folder(out, request, **kw):
        pass
    with pytest.raises(OutputError, match="cannot resume: seeds was 2, now 3"), \
            results_folder(out, {**request, "seeds": 3}, resume=True, **kw):
        pass
    with results_folder(out, {**request, "command": "b"}, resume=True, **kw) as store:
        assert store.load("j0") == {"done": True}
    with results_folder(out, request, force=True, **kw) as store:
        assert store.load("j0") is None


def test_a_job_carries_its_world_file(tmp_path: Path) -> None:
    """A Ray node has none of this machine's files: the config holds the world's text."""
    world = tmp_path / "maze.toml"
    shutil.copy(bundled_worlds()["small"], world)
    config = job_config("directional", str(world), eval_episodes=2)
    here = run_job(config, 3)
    shipped = portable_config(config)
    world.unlink()
    there = run_job(shipped, 3)
    assert there["eval"] == here["eval"]


def test_a_ray_address_that_does_not_answer_is_one_error(tmp_path: Path) -> None:
    start = time.monotonic()
    with pytest.raises(BackendError, match="no Ray cluster answers there"):
        check_address("127.0.0.1:9", timeout_s=2.0)
    assert time.monotonic() - start < RAY_CONNECT_TIMEOUT_S
    with pytest.raises(BackendError, match="expected HOST:PORT"):
        check_address("headnode")
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nworld = "small"\nseeds = 1\neval_episodes = 1\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "robopursuit", "sweep", str(spec), "--out",
                           str(out), "--backend", "ray", "--address", "127.0.0.1:9"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no Ray cluster answers" in proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()


def test_no_ray_is_one_message_naming_the_extra(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(BackendError, match=r'pip install "robopursuit\[ray\]"'):
        run_jobs(jobs_for(tmp_path / "calls", 1), record_call, backend="ray", progress=False)
