"""Faults that must never pass for success (issue 24): a full disk, SIGTERM, tampered run
files, impossible settings, user code that fails, and messages that name the right source.

A full disk is stood in for by a file-size limit (``RLIMIT_FSIZE``, with SIGXFSZ ignored,
so a write past it fails with EFBIG as one past a full disk fails with ENOSPC) in a
subprocess: the real write path, Rerun's file sink included. Each subprocess first finds
its kernels in the numba cache (an in-process run warms it), so that only the outputs
under test are written.
"""

from __future__ import annotations

import json
import math
import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import Robopursuit
from tests.usermodules import write_module

REPO = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "robopursuit"]
#: A generous bound for a subprocess command (the machine is shared; nothing is timed).
TIMEOUT_S = 300


def limited_to(n_bytes: int):
    """A `preexec_fn`: files this process writes may grow to `n_bytes`; a write past that
    fails (EFBIG) instead of killing the process (SIGXFSZ ignored), as on a full disk."""
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, n_bytes))
    return limit


def cli(args: list[str], cwd: Path, limit: int | None = None) -> subprocess.CompletedProcess:
    """``robopursuit ARGS`` of this tree in a subprocess, optionally under a size limit."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([*CLI, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=TIMEOUT_S, preexec_fn=limited_to(limit) if limit else None)


def error_lines(stderr: str) -> list[str]:
    """The lines of stderr that are not numba's compile notices."""
    return [line for line in stderr.splitlines()
            if line.strip() and not line.startswith("robopursuit: compil")]


# -- 1. a full disk ----------------------------------------------------------------------


def test_a_recording_cut_short_by_a_full_disk_is_an_error_and_renamed(
        tmp_path: Path, robopursuit: Robopursuit) -> None:
    assert robopursuit("run", "small", "--episodes", "1").returncode == 0  # kernels cached
    done = cli(["run", "small", "--episodes", "3", "--record", "x.rrd"], tmp_path,
               limit=100_000)
    assert done.returncode == 1, done.stderr
    lines = error_lines(done.stderr)
    assert len(lines) == 1, lines  # one line of ours; Rerun's own error lines left out
    assert re.match(r"robopursuit run: error: --record: x\.rrd: the recording is incomplete",
                    lines[0])
    assert "x.incomplete.rrd" in lines[0] and "recorded" not in done.stderr
    assert not (tmp_path / "x.rrd").exists()
    assert (tmp_path / "x.incomplete.rrd").stat().st_size == 100_000


def test_a_complete_recording_passes_the_check_and_a_truncated_one_is_renamed(
        tmp_path: Path, small) -> None:
    from robopursuit.recording import Recorder, RecordingError, finish_recording_file
    from robopursuit.simulation import Simulation

    path = tmp_path / "r.rrd"
    with Recorder.open(small, path) as recorder:
        recorder.record_episode(Simulation(small, seed=0), 0)
    finish_recording_file(path)  # complete: nothing happens
    assert path.exists()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # what a full disk leaves: no footer
    with pytest.raises(RecordingError, match=r"r\.rrd: the recording is incomplete.*bytes "
                       r"free.*kept as .*r\.incomplete\.rrd"):
        finish_recording_file(path)
    assert not path.exists() and (tmp_path / "r.incomplete.rrd").exists()


def test_train_on_a_full_disk_is_one_line_and_leaves_no_run_folder(
        tmp_path: Path, robopursuit: Robopursuit) -> None:
    warm = robopursuit("train", "small", "--episodes", "1", "--out", str(tmp_path / "warm"),
                       "--no-progress")
    assert warm.returncode == 0, warm.stderr
    done = cli(["train", "small", "--episodes", "2", "--out", "run", "--no-progress"],
               tmp_path, limit=1_000)  # config.json is ~3 kB
    assert done.returncode == 1, done.stderr
    lines = error_lines(done.stderr)
    assert lines == [f"robopursuit train: error: {Path('run') / 'config.json'}: could not be "
                     "written completely (File too large)"], lines
    assert not (tmp_path / "run").exists()  # the folder it made is removed again


def test_a_sweep_on_a_full_disk_is_one_line_not_a_success(
        tmp_path: Path, robopursuit: Robopursuit) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nworld = "small"\nseeds = 1\neval_episodes = 1\n[grid]\n'
                    '"sensor.range_sigma_m" = [0.2]\n', encoding="utf-8")
    warm = robopursuit("sweep", str(spec), "--out", str(tmp_path / "warm"), "--workers", "1",
                       "--no-progress")
    assert warm.returncode == 0, warm.stderr
    done = cli(["sweep", "s.toml", "--out", "out", "--workers", "1", "--no-progress"],
               tmp_path, limit=2_000)  # sweep.json fits; a job's result.json does not
    assert done.returncode == 1, done.stderr
    lines = error_lines(done.stderr)
    assert len(lines) == 1 and "could not be written completely (File too large)" in lines[0]
    assert "Traceback" not in done.stderr and "results in" not in done.stdout


def test_atomic_writes_leave_the_old_file_and_no_temporary(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    import errno

    from robopursuit import files

    path = tmp_path / "a.json"
    files.write_json_atomic(path, {"old": 1})

    def full(tmp: Path) -> None:
        tmp.write_text("half", encoding="utf-8")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(files.WriteError, match=r"a\.json: could not be written completely "
                       r"\(No space left on device\)"):
        files.write_atomic(path, full)
    assert json.loads(path.read_text()) == {"old": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


# -- 2. SIGTERM --------------------------------------------------------------------------


def test_sigterm_finalizes_the_recording_prints_the_summary_and_exits_143(
        tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = tmp_path / "stdout.txt"
    with out.open("w") as sink:
        proc = subprocess.Popen([*CLI, "run", "small", "--episodes", "1000", "--record",
                                 "t.rrd"], cwd=tmp_path, env=env, stdout=sink,
                                stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + TIMEOUT_S
    while "episode" not in out.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    stderr = proc.communicate(timeout=TIMEOUT_S)[1]
    assert proc.returncode == 143, stderr
    assert stderr.rstrip().endswith("robopursuit run: terminated (SIGTERM)")
    assert "Traceback" not in stderr
    played = [line for line in out.read_text().splitlines() if line.startswith("episode")]
    assert f"small: {len(played)} episodes, score" in out.read_text().splitlines()[-1]
    RrdReader(tmp_path / "t.rrd").store()  # the footer is there
    done = subprocess.run(["rerun", "rrd", "verify", str(tmp_path / "t.rrd")],
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 0, done.stderr


# -- 3. tracebacks -----------------------------------------------------------------------


def tiny_sweep(folder: Path, grid: str = '"sensor.range_sigma_m" = [0.2, 0.6]',
               head: str = 'world = "small"\nseeds = 1\neval_episodes = 2') -> Path:
    spec = folder / "s.toml"
    spec.write_text(f"[sweep]\n{head}\n[grid]\n{grid}\n", encoding="utf-8")
    return spec


@pytest.mark.parametrize(("edit", "problem"), [
    (lambda r: r["eval"][next(iter(r["eval"]))][0].update(score=math.nan),
     r"episode 0 has score nan, not a finite number"),
    (lambda r: r["eval"][next(iter(r["eval"]))].pop(),
     r"has 1 episodes, the job's config 2"),
    (lambda r: r.update(seed=7), r"it is the result of .* seed 7"),
])
def test_a_tampered_result_json_is_refused_on_sweep_resume(
        tmp_path: Path, robopursuit: Robopursuit, edit, problem: str) -> None:
    spec, out = tiny_sweep(tmp_path), tmp_path / "out"
    assert robopursuit("sweep", str(spec), "--out", str(out), "--workers", "1",
                       "--no-progress").returncode == 0
    result = sorted(out.glob("jobs/*/result.json"))[0]
    data = json.loads(result.read_text())
    edit(data)
    result.write_text(json.dumps(data), encoding="utf-8")  # NaN written as JSON's NaN
    done = robopursuit("sweep", str(spec), "--out", str(out), "--workers", "1",
                       "--no-progress", "--resume")
    assert done.returncode == 2
    assert re.search(rf"error: {re.escape(str(result))}: not a result of job .*{problem}",
                     done.stderr), done.stderr


def test_a_tampered_result_json_is_refused_on_experiment_resume(
        tmp_path: Path, robopursuit: Robopursuit) -> None:
    out = tmp_path / "e"
    args = ["experiment", "phase2", "small", "--seeds", "1", "--episodes", "1",
            "--eval-episodes", "1", "--workers", "1", "--no-progress", "--out", str(out)]
    assert robopursuit(*args).returncode == 0
    result = sorted(out.glob("jobs/*/result.json"))[0]
    text = re.sub(r'"score": [-0-9.e]+', '"score": NaN', result.read_text(), count=1)
    result.write_text(text, encoding="utf-8")
    done = robopursuit(*args, "--resume")
    assert done.returncode == 2 and "not a finite number" in done.stderr, done.stderr


@pytest.mark.parametrize(("text", "pattern"), [
    ("", r"s\.toml: the file is empty"),
    ('[sweep]\nworld = "small"\n[grid]\n"sensor.range_sigma_m" = [0.2, 0.6, 0.2]',
     r"\[grid\] 'sensor.range_sigma_m': the value 0.2 is given twice"),
    ('[sweep]\nname = "../../escape"\n[grid]\n"sensor.range_sigma_m" = [0.2]',
     r"\[sweep\] name: '../../escape' is not a plain name"),
])
def test_sweep_files_that_would_run_the_wrong_thing_are_refused(
        tmp_path: Path, robopursuit: Robopursuit, text: str, pattern: str) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(text, encoding="utf-8")
    done = robopursuit("sweep", str(spec), "--out", str(tmp_path / "out"))
    assert done.returncode == 2
    assert re.search(pattern, done.stderr), done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "out").exists()


USER_CODE = """
import numpy as np

def raises(obs):
    raise RuntimeError("my bug")

def two_arguments(obs, extra):
    return np.zeros(2)

class Raises:
    def __init__(self, ctx):
        pass

    def decide(self, obs):
        return 1 / 0

class FailsToBuild:
    def __init__(self, ctx):
        raise ValueError("no map for me")

    def decide(self, obs):
        return 0
"""


@pytest.mark.parametrize(("attr", "pattern"), [
    ("raises", r"pursuer controller '{spec}': the policy function raised RuntimeError: my "
               r"bug \(at .*{module}\.py:5, in raises\)"),
    ("two_arguments", r"controller '{spec}': a policy function is called with one argument, "
                      r"the Observation, but its signature is \(obs, extra\); .*"),
    ("Raises", r"pursuer controller '{spec}': decide\(obs\) raised ZeroDivisionError: "
               r"division by zero \(at .*{module}\.py:15, in decide\)"),
    ("FailsToBuild", r"controller '{spec}': building it for pursuer_0 raised ValueError: "
                     r"no map for me \(at .*{module}\.py:19, in __init__\)"),
])
def test_user_code_that_fails_is_one_line_naming_the_spec(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, robopursuit: Robopursuit,
        attr: str, pattern: str) -> None:
    module = write_module(tmp_path, monkeypatch, USER_CODE)
    spec = f"{module}:{attr}"
    done = robopursuit("run", "small", "--episodes", "1", "--pursuers", spec)
    assert done.returncode == 2
    lines = error_lines(done.stderr)
    assert len(lines) == 1, lines
    assert re.fullmatch(r"robopursuit run: error: "
                        + pattern.format(spec=re.escape(spec), module=module), lines[0]), lines
    assert "small.toml" not in lines[0]  # the flag's value, not the world file's


def test_a_user_policy_that_raises_keeps_its_exception_as_the_cause(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, small) -> None:
    from robopursuit.registry import SpecError
    from robopursuit.simulation import Simulation

    module = write_module(tmp_path, monkeypatch, USER_CODE)
    world = small.with_overrides(pursuers={"controller": f"{module}:raises"})
    with pytest.raises(SpecError) as caught:
        Simulation(world, seed=0).run_episode()
    assert isinstance(caught.value.__cause__, RuntimeError)  # for a debugger's traceback


# -- 4. settings over budget -------------------------------------------------------------


def test_a_tiny_control_step_is_refused_up_front_with_the_figure(
        robopursuit: Robopursuit) -> None:
    done = robopursuit("run", "small", "--set", "physics.control_dt_s=1e-9")
    assert done.returncode == 2
    assert done.stderr.startswith(
        "robopursuit run: error: --set: [physics] control_dt_s: an episode could take "
        "60,000,000,000 physics steps (time_limit_s 60 s / control_dt_s 1e-09 s × 1 "
        "substeps), more than the budget of 10,000,000"), done.stderr
    assert "ROBOPURSUIT_STEP_BUDGET" in done.stderr and not done.stdout


def test_the_step_budget_names_the_key_changed_and_can_be_raised(
        small, monkeypatch: pytest.MonkeyPatch) -> None:
    from robopursuit.world import DEFAULT_STEP_BUDGET, WorldError, episode_physics_steps

    assert max(episode_physics_steps(small), 4_500) <= DEFAULT_STEP_BUDGET
    with pytest.raises(WorldError, match=r"^--set: \[game\] time_limit_s: an episode could "
                       r"take 300,000,000 physics steps"):
        small.with_overrides(source="--set", game={"time_limit_s": 1e7})
    monkeypatch.setenv("ROBOPURSUIT_STEP_BUDGET", "1e9")
    assert small.with_overrides(game={"time_limit_s": 1e7}).game.time_limit_s == 1e7
    monkeypatch.setenv("ROBOPURSUIT_STEP_BUDGET", "lots")
    with pytest.raises(WorldError, match="ROBOPURSUIT_STEP_BUDGET: expected a whole number"):
        small.with_overrides(game={"time_limit_s": 10.0})


# -- 5. silent wrong results -------------------------------------------------------------


def test_an_edited_episodes_done_is_refused_before_metrics_are_cut(
        tmp_path: Path, robopursuit: Robopursuit) -> None:
    out = tmp_path / "run"
    assert robopursuit("train", "small", "--episodes", "4", "--out", str(out),
                       "--no-progress").returncode == 0
    checkpoint = out / "checkpoint.json"
    data = json.loads(checkpoint.read_text())
    data["episodes_done"] = 1
    checkpoint.write_text(json.dumps(data), encoding="utf-8")
    rows = (out / "metrics.csv").read_text()
    done = robopursuit("train", "small", "--episodes", "6", "--out", str(out), "--resume",
                       "--no-progress")
    assert done.returncode == 2
    assert "episodes_done = 1, but its pursuer learners have learned 4 episodes" in done.stderr
    assert (out / "metrics.csv").read_text() == rows  # nothing was cut


@pytest.mark.parametrize(("learners", "flag"), [("pursuers", "--pursuers"),
                                                ("evader", "--evader"),
                                                ("both", "--evader")])
def test_train_refuses_a_controller_for_the_side_that_learns(
        tmp_path: Path, robopursuit: Robopursuit, learners: str, flag: str) -> None:
    value = "directional" if flag == "--pursuers" else "greedy"
    done = robopursuit("train", "small", "--learners", learners, flag, value,
                       "--out", str(tmp_path / "run"))
    assert done.returncode == 2
    assert f"error: {flag}: the " in done.stderr and "learn in this run" in done.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("action", [np.zeros((1, 2)), np.zeros(3), [[0.1, 0.2]]])
def test_a_continuous_action_of_another_shape_is_refused(action) -> None:
    from robopursuit.envs import MotionEnv

    env = MotionEnv("pursuer", "small", action_type="continuous")
    env.reset(seed=0)
    assert not env.action_space.contains(np.asarray(action, dtype=np.float32))
    with pytest.raises(ValueError, match="continuous motion action"):
        env.step(action)
    env.step(np.zeros(2, dtype=np.float32))  # the (2,) one is fine


# -- 6. overwrites -----------------------------------------------------------------------


@pytest.mark.parametrize("make", ["MotionEnv", "BehaviorEnv", "MotionParallelEnv",
                                  "BehaviorParallelEnv"])
def test_an_env_refuses_to_overwrite_a_recording_unless_told(tmp_path: Path,
                                                             make: str) -> None:
    from robopursuit import envs
    from robopursuit.recording import RecordingError

    path = tmp_path / "existing.rrd"
    path.write_bytes(b"keep me")
    with pytest.raises(RecordingError, match=r"record: .*existing\.rrd exists; pass "
                       r"record_overwrite=True"):
        getattr(envs, make)(world="small", record=str(path))
    assert path.read_bytes() == b"keep me"
    env = getattr(envs, make)(world="small", record=str(path), record_overwrite=True)
    env.reset(seed=0)
    env.close()
    assert path.read_bytes() != b"keep me"


# -- 7. messages that name the right source ----------------------------------------------


def test_env_keyword_errors_name_the_keyword() -> None:
    from robopursuit.envs import BehaviorEnv
    from robopursuit.world import WorldError

    with pytest.raises(WorldError, match=r"^keyword n_pursuers: \[pursuers\] count: 9 "):
        BehaviorEnv(world="small", n_pursuers=9)
    with pytest.raises(WorldError, match=r"^keyword opponents: \[opponents\] pursuer_1: "
                       r"unknown pursuer controller 'nope'"):
        BehaviorEnv(world="small", opponents="nope")
    with pytest.raises(WorldError, match=r"^keyword estimator: \[estimation\] method: "):
        BehaviorEnv(world="small", estimator="nope")


def test_a_set_value_that_breaks_another_key_is_blamed_on_set(
        robopursuit: Robopursuit) -> None:
    done = robopursuit("run", "small", "--set", "arena.cell_m=0.01")
    assert done.returncode == 2
    assert done.stderr.startswith("robopursuit run: error: --set: [pursuers] starts: ")
    assert "(with arena.cell_m=0.01 on " in done.stderr


@pytest.mark.parametrize("kind", ["folder", "file"])
def test_a_cwd_entry_named_like_a_bundled_world_does_not_hide_it(
        tmp_path: Path, robopursuit: Robopursuit, kind: str) -> None:
    shadow = tmp_path / "small"
    if kind == "folder":
        shadow.mkdir()
    else:
        shadow.write_text("not a world", encoding="utf-8")
    done = robopursuit("run", "small", "--episodes", "1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1].startswith("small: 1 episodes")
    there = robopursuit("run", "./small", "--episodes", "1", cwd=tmp_path)
    assert there.returncode == 2  # a path names the entry itself


# -- 9. start-up -------------------------------------------------------------------------


def test_the_ci_quantile_is_scipy_stats_bit_for_bit() -> None:
    from scipy import stats as scipy_stats

    from robopursuit.stats import t_quantile

    for df in (1, 2, 3, 5, 9, 19, 49, 99, 999):
        for level in (0.5, 0.9, 0.95, 0.99):
            q = 0.5 + level / 2
            assert t_quantile(q, df) == float(scipy_stats.t.ppf(q, df))


def test_a_run_does_not_import_scipy_stats(tmp_path: Path) -> None:
    code = ("import sys\nfrom robopursuit.cli import main\n"
            "assert main(['run', 'small', '--episodes', '3']) == 0\n"
            "print('scipy.stats' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=TIMEOUT_S,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "False"


KERNEL = """
import pathlib, sys, time
from robopursuit.compiling import njit

@njit(cache=True)
def kernel(x):
    total = 0.0
    for i in range(x.shape[0]):
        total += x[i] * x[i]
    return total

if __name__ == "__main__":
    import numpy as np
    here = pathlib.Path(__file__).parent
    (here / f"ready_{sys.argv[1]}").touch()
    while len(list(here.glob("ready_*"))) < 2:  # start compiling together
        time.sleep(0.01)
    kernel(np.ones(3))
    print(sum(kernel._cache_misses.values()))
"""


def test_two_processes_compile_a_kernel_once_between_them(tmp_path: Path) -> None:
    """The compile lock (`compiling.QuickLoadCache`): of two processes that miss the cache
    at once, one compiles and the other waits and loads (xdist workers, pool workers)."""
    (tmp_path / "kernel_mod.py").write_text(KERNEL, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(tmp_path)])}
    procs = [subprocess.Popen([sys.executable, str(tmp_path / "kernel_mod.py"), str(k)],
                              cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for k in range(2)]
    misses = []
    for proc in procs:
        out, err = proc.communicate(timeout=TIMEOUT_S)
        assert proc.returncode == 0, err
        misses.append(int(out.split()[-1]))
    assert sorted(misses) == [0, 1]


def test_the_ukf_fallback_kernel_gives_what_one_pass_gives(small) -> None:
    """The fused UKF update leaves a pair whose covariance has no Cholesky factor to a
    kernel of its own (compiled only when needed, so a first run does not compile
    ``np.linalg.eigh``): the result is the one pass of the robust code over every pair."""
    from robopursuit.estimation import ukf

    est = ukf.UKFEstimator(small)
    bank, n = est.bank, small.n_robots
    rng = np.random.default_rng(0)
    t_count = n * n
    x = rng.normal(5.0, 1.0, (t_count, 4))
    a = rng.normal(size=(t_count, 4, 4))
    p = a @ a.transpose(0, 2, 1) + np.eye(4)
    p[1] = np.diag([0.01, 0.01, -0.5, 1.0])  # pair (0, 1): not positive definite
    status = np.ones((n, n), np.int8)
    status[0, 1] = status[1, 0] = status[0, 2 % n] = 0
    np.fill_diagonal(status, 1)
    state = (x, p, np.ones(t_count, bool))
    rest = (rng.uniform(1, 3, (n, 2)), rng.uniform(1, 4, (n, n)), rng.uniform(-3, 3, (n, n)),
            np.full((n, n), 0.2), status, 0.01, bank.wm, bank.wc, bank.scale, est.dominance,
            est.gate_nis, np.full(t_count, 0.5))

    def run(*kernels) -> list[np.ndarray]:
        xs, ps, init = (s.copy() for s in state)
        nis, failed = np.full((n, n), np.nan), np.zeros(t_count, bool)
        if len(kernels) == 1:  # every pair through the robust code, in turn
            failed[:] = True
        counts = [k(xs, ps, init, *rest, nis, failed) for k in kernels]
        assert not failed.any()
        return [xs, ps, init, nis, np.array(counts[:1])]

    split = run(ukf._estimator_update_kernel, ukf._estimator_update_fallback_kernel)
    whole = run(ukf._estimator_update_fallback_kernel)
    assert split[-1][0] == 1  # the one pair left to the fallback
    for a_, b_ in zip(split[:-1], whole[:-1], strict=True):
        np.testing.assert_array_equal(a_, b_)


def test_the_batch_ukf_leaves_the_same_pairs_to_the_fallback(small) -> None:
    """The batched core's UKF (`batch.kernels.ukf_worlds`) runs the fused update per world;
    a world with a pair whose covariance has no Cholesky factor is finished by
    `ukf_fallback_worlds` (its fallback pairs, then its beliefs): the numbers are those of
    the single-world path (`BatchedUKF.update_tracks`, then `track_beliefs`) world by
    world, and the world without such a pair is done in the first call."""
    from robopursuit.batch import kernels
    from robopursuit.estimation import ukf
    from robopursuit.sensors import OwnState

    est = ukf.UKFEstimator(small)
    bank, n = est.bank, small.n_robots
    worlds, t_count = 2, n * n
    rng = np.random.default_rng(1)
    x = rng.normal(5.0, 1.0, (worlds * t_count, 4))
    a = rng.normal(size=(worlds * t_count, 4, 4))
    p = a @ a.transpose(0, 2, 1) + np.eye(4)
    p[t_count + 1] = np.diag([0.01, 0.01, -0.5, 1.0])  # world 1, pair (0, 1): not PD
    init = np.ones(worlds * t_count, bool)
    own = rng.uniform(1, 3, (worlds, n, 2))
    own_vel = rng.normal(0, 0.3, (worlds, n, 2))
    z_r, z_b = rng.uniform(1, 4, (worlds, n, n)), rng.uniform(-3, 3, (worlds, n, n))
    sigma_r = np.full((worlds, n, n), 0.2)
    status = np.zeros((worlds, n, n), np.int8)
    status[:, np.arange(n), np.arange(n)] = 1
    speed_var = np.full(worlds * t_count, 0.25)
    var_b = 0.01

    single = []  # the single-world path, world by world
    for w in range(worlds):
        lo, hi = w * t_count, (w + 1) * t_count
        one = ukf.BatchedUKF(t_count, est.params)
        one.x, one.P = x[lo:hi].copy(), p[lo:hi].copy()
        flags, nis = init[lo:hi].copy(), np.full((n, n), np.nan)
        args = (one.x, one.P, flags, own[w], z_r[w], z_b[w], sigma_r[w], status[w], var_b,
                one.wm, one.wc, one.scale, est.dominance, est.gate_nis, speed_var[lo:hi],
                nis, np.zeros(t_count, bool))
        left = ukf._estimator_update_kernel(*args)
        if left:
            ukf._estimator_update_fallback_kernel(*args)
        mean, vel, cov = one.track_beliefs(OwnState(own[w], own_vel[w]))
        single.append((left, one.x, one.P, flags, nis, mean, vel, cov))
    assert [s[0] for s in single] == [0, 1]

    xb, pb, ib = x.copy(), p.copy(), init.copy()
    nis = np.full((worlds, n, n), np.nan)
    mean, vel = np.zeros((worlds, n, n, 2)), np.zeros((worlds, n, n, 2))
    cov = np.zeros((worlds, n, n, 2, 2))
    failed = np.zeros(worlds * t_count, bool)
    active = np.ones(worlds, bool)
    common = (xb, pb, ib, own, own_vel, z_r, z_b, sigma_r, status, var_b, bank.wm, bank.wc,
              bank.scale, est.dominance, est.gate_nis, speed_var, nis)
    left = kernels.ukf_worlds(active, False, *common, 0.1, 1.0, np.eye(4), 1e9,
                              x.copy(), p.copy(), mean, vel, cov, failed)
    assert left == 1 and failed[t_count + 1] and failed.sum() == 1
    kernels.ukf_fallback_worlds(active, *common, mean, vel, cov, failed)
    assert not failed.any()
    for w, (_, xs, ps, flags, nis_w, mean_w, vel_w, cov_w) in enumerate(single):
        lo, hi = w * t_count, (w + 1) * t_count
        for got, want in [(xb[lo:hi], xs), (pb[lo:hi], ps), (ib[lo:hi], flags),
                          (nis[w], nis_w), (mean[w], mean_w), (vel[w], vel_w),
                          (cov[w], cov_w)]:
            np.testing.assert_array_equal(got, want)
