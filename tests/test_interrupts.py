"""Ctrl-C, as a terminal sends it (SIGINT to the whole process group), at several moments
of the commands: a prompt exit 130 without a traceback, no process left running (pool
workers, Ray's processes), and a state that ``--resume`` completes without redoing
finished jobs."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import psutil
import pytest

CLI = [sys.executable, "-m", "robopursuit"]
#: A generous bound on how long an interrupted command takes to exit (tests never time
#: anything more closely: the machine is shared).
EXIT_TIMEOUT_S = 30.0


@dataclass
class Interrupted:
    returncode: int
    stdout: str
    stderr: str
    left_running: list[str]


def interrupt(args: list[str], cwd: Path, when: Callable[[subprocess.Popen], bool],
              presses: int = 1, cli: list[str] = CLI) -> Interrupted:
    """Start ``robopursuit ARGS`` in `cwd` (its stdout goes to ``cwd/stdout.txt``), wait
    for `when`, press Ctrl-C `presses` times (0.3 s apart), and report how it ended and
    which of its processes outlived it."""
    stdout = cwd / "stdout.txt"
    with stdout.open("w") as sink:
        proc = subprocess.Popen([*cli, *args], cwd=cwd, stdout=sink, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
    deadline = time.monotonic() + 300
    while not when(proc):
        assert proc.poll() is None, f"ended before the moment: {proc.communicate()}"
        assert time.monotonic() < deadline, "the moment never came"
        time.sleep(0.05)
    kids = psutil.Process(proc.pid).children(recursive=True)
    for k in range(presses):
        if k:
            time.sleep(0.3)
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            break
    try:
        _, err = proc.communicate(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
        pytest.fail(f"no exit within {EXIT_TIMEOUT_S} s of Ctrl-C: {err}")
    left = []
    time.sleep(0.5)  # what was signalled to end has had time to end
    for kid in kids:
        try:
            if kid.status() != psutil.STATUS_ZOMBIE:
                left.append(" ".join(kid.cmdline()) or kid.name())
                kid.kill()
        except psutil.NoSuchProcess:
            pass
    return Interrupted(proc.returncode, stdout.read_text(), err, left)


def importing(proc: subprocess.Popen) -> bool:
    """The package is importing (numpy is loaded: robopursuit's imports have begun)."""
    try:
        return "numpy" in Path(f"/proc/{proc.pid}/maps").read_text()
    except OSError:
        return False


def results_in(folder: Path, n: int = 1) -> Callable[[subprocess.Popen], bool]:
    """At least `n` jobs have saved their result."""
    return lambda proc: len(list(folder.glob("jobs/*/result.json"))) >= n


def workers_started(n: int) -> Callable[[subprocess.Popen], bool]:
    def check(proc: subprocess.Popen) -> bool:
        try:
            kids = psutil.Process(proc.pid).children()
        except psutil.NoSuchProcess:
            return False
        return sum("resource_tracker" not in " ".join(k.cmdline()) for k in kids) >= n
    return check


def assert_clean(result: Interrupted) -> None:
    assert result.returncode == 130, result.stderr
    assert "Traceback" not in result.stderr and "interrupted" in result.stderr
    assert result.left_running == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("launcher", ["python -m", "console script"])
def test_ctrl_c_while_importing_exits_130_quietly(tmp_path: Path, launcher: str) -> None:
    cli = CLI
    if launcher == "console script":
        script = shutil.which("robopursuit")
        if script is None:
            pytest.skip("the console script is not installed")
        cli = [script]
    assert_clean(interrupt(["run", "small", "--episodes", "1000"], tmp_path, importing,
                           cli=cli))


def test_an_interrupted_run_prints_the_summary_of_its_episodes(tmp_path: Path) -> None:
    result = interrupt(["run", "small", "--episodes", "1000", "--seed", "3"], tmp_path,
                       lambda proc: "episode" in (tmp_path / "stdout.txt").read_text())
    assert_clean(result)
    lines = result.stdout.splitlines()
    played = [line for line in lines if line.startswith("episode")]
    assert f"{len(played)} episodes, score" in lines[-1]


class _Finalized:
    """An object whose finalizer is where Ctrl-C lands, as it can in pymunk's (which frees
    a space from an ffi.gc callback): Python prints the interrupt and drops it."""

    def __del__(self) -> None:
        signal.raise_signal(signal.SIGINT)


@contextlib.contextmanager
def sigint_restored():
    """`robopursuit.interrupts`, with SIGINT's handler and the unraisable hook put back as
    they were after the block (pytest's own)."""
    from robopursuit import interrupts

    hook, handler = sys.unraisablehook, signal.getsignal(signal.SIGINT)
    try:
        yield interrupts
    finally:
        sys.unraisablehook = interrupts._previous_hook = hook
        signal.signal(signal.SIGINT, handler)
        interrupts._lost = False


@pytest.fixture
def lost_interrupts_caught():
    """The command line's Ctrl-C handling (`interrupts.install`) for the test's length."""
    with sigint_restored() as interrupts:
        interrupts.install()
        yield interrupts


@pytest.fixture
def pythons_own_sigint():
    """SIGINT with Python's default handler for the test's length."""
    with sigint_restored() as interrupts:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        yield interrupts


def test_a_ctrl_c_dropped_by_a_finalizer_is_raised_at_the_next_step(
        lost_interrupts_caught) -> None:
    from robopursuit import Simulation

    sim = Simulation.from_world("small", seed=1)
    sim.reset()
    sim.step()
    _Finalized()  # dies at once; its KeyboardInterrupt cannot propagate from there
    assert lost_interrupts_caught._lost
    with pytest.raises(KeyboardInterrupt):
        sim.step()
    assert not lost_interrupts_caught._lost  # raised once, not at every step after
    sim.step()


def test_a_ctrl_c_that_code_swallows_is_raised_again_at_the_next_step(
        lost_interrupts_caught) -> None:
    from robopursuit import Simulation

    sim = Simulation.from_world("small", seed=1)
    sim.reset()
    with contextlib.suppress(BaseException):  # code that should not, but does, catch it
        signal.raise_signal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        sim.step()
    sim.step()  # once
    try:
        signal.raise_signal(signal.SIGINT)
    except KeyboardInterrupt:
        lost_interrupts_caught.handled()  # dealt with: not raised again
    sim.step()


def test_a_ctrl_c_inside_pymunk_is_held_until_the_next_step(lost_interrupts_caught) -> None:
    import pymunk

    from robopursuit import Simulation

    # Code compiled as if it were pymunk's: where Chipmunk calls back into Python.
    inside = str(Path(pymunk.__file__).parent / "callbacks_of_a_test.py")
    seen: list[bool] = []
    pymunk_code = compile("seen.append(interrupts.in_pymunk(sys._getframe()))\n"
                          "signal.raise_signal(signal.SIGINT)\n", inside, "exec")
    exec(pymunk_code, {"seen": seen, "interrupts": lost_interrupts_caught, "sys": sys,
                       "signal": signal})  # no KeyboardInterrupt in there
    assert seen == [True] and lost_interrupts_caught._lost
    assert not lost_interrupts_caught.in_pymunk(sys._getframe())
    sim = Simulation.from_world("small", seed=1)
    sim.reset()
    with pytest.raises(KeyboardInterrupt):
        sim.step()
    with pytest.raises(KeyboardInterrupt):  # outside pymunk: at once, as Python's own
        signal.raise_signal(signal.SIGINT)


def storm(mode: str, cycles: int) -> int:
    """Run `tests/interrupt_storm.py` (see there): it must end cleanly, with no Chipmunk
    error; returns how many of its cycles were interrupted."""
    script = Path(__file__).resolve().parent / "interrupt_storm.py"
    done = subprocess.run([sys.executable, str(script), mode, str(cycles)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Chipmunk" not in done.stderr
    counts = re.search(r"cycles (\d+) interrupted (\d+)", done.stderr)
    assert counts, done.stderr[-2000:]
    return int(counts[2])


def test_a_storm_of_ctrl_c_against_pymunk_leaves_no_space_broken() -> None:
    # Python's own handler lets an interrupt land in pymunk's code, which can leave a
    # Chipmunk space locked: 'Aborting due to Chipmunk error: ... !space->locked', or a
    # segmentation fault (7 of 7 runs of 20,000 cycles died so, here). Held back, 0 of 6.
    assert 300 < storm("shield", 3000) < 3000  # it did land, and most cycles finished


def test_a_storm_of_ctrl_c_against_an_env_leaves_no_space_broken() -> None:
    # An RL loop that catches Ctrl-C and goes on, with no command line around it: the
    # handler every Simulation puts in (`interrupts.shield`) keeps interrupts out of
    # pymunk. With Python's own ('env-plain'), 5 of 5 storms of 1,500 cycles died here (a
    # Chipmunk abort or a segmentation fault); shielded, 0 of 4.
    assert 150 < storm("library", 1500) < 1500


def test_a_simulation_shields_only_pythons_own_handler_in_the_main_thread(
        pythons_own_sigint) -> None:
    import threading

    from robopursuit import Simulation

    interrupts = pythons_own_sigint
    from_thread: list[bool] = []
    worker = threading.Thread(target=lambda: from_thread.append(interrupts.shield()))
    worker.start()
    worker.join()
    assert from_thread == [False]  # signal handlers belong to the main thread
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    Simulation.from_world("small", seed=1)
    assert signal.getsignal(signal.SIGINT) is interrupts.on_interrupt_in_library
    assert sys.unraisablehook is interrupts._keep_lost_interrupt

    def users_own(signum, frame) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, users_own)
    assert not interrupts.shield()
    Simulation.from_world("small", seed=1)
    assert signal.getsignal(signal.SIGINT) is users_own  # a handler someone set stays


def test_an_application_opts_out_of_the_shield_before_or_after_a_simulation(
        pythons_own_sigint) -> None:
    from robopursuit import Simulation

    interrupts = pythons_own_sigint
    hook = sys.unraisablehook
    try:
        Simulation.from_world("small", seed=1)
        assert signal.getsignal(signal.SIGINT) is interrupts.on_interrupt_in_library
        interrupts.leave_signals_alone()  # after: what the shield installed is taken out
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert sys.unraisablehook is not interrupts._keep_lost_interrupt
        sim = Simulation.from_world("small", seed=1)  # before: nothing is installed
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert not interrupts.shield()
        with pytest.raises(KeyboardInterrupt):  # Python's own handler, as without us
            signal.raise_signal(signal.SIGINT)
        sim.step()
    finally:
        interrupts.allow_shield()
        sys.unraisablehook = hook
    Simulation.from_world("small", seed=1)
    assert signal.getsignal(signal.SIGINT) is interrupts.on_interrupt_in_library


def test_a_shielded_ctrl_c_the_caller_caught_is_not_raised_again(pythons_own_sigint) -> None:
    import pymunk

    from robopursuit import Simulation

    interrupts = pythons_own_sigint
    sim = Simulation.from_world("small", seed=1)
    sim.reset()
    with pytest.raises(KeyboardInterrupt):  # outside pymunk: at once, as Python's own
        signal.raise_signal(signal.SIGINT)
    sim.step()  # caught and dealt with by the caller: the loop goes on
    inside = str(Path(pymunk.__file__).parent / "callbacks_of_a_test.py")
    exec(compile("signal.raise_signal(signal.SIGINT)\n", inside, "exec"), {"signal": signal})
    assert interrupts._lost  # inside pymunk: held back ...
    with pytest.raises(KeyboardInterrupt):
        sim.step()  # ... until the next step
    sim.step()


def test_other_ignored_exceptions_still_reach_the_previous_hook(
        lost_interrupts_caught) -> None:
    seen = []
    lost_interrupts_caught._previous_hook = seen.append

    class Failing:
        def __del__(self) -> None:
            raise ValueError("in a finalizer")

    Failing()
    assert [u.exc_type for u in seen] == [ValueError]
    assert not lost_interrupts_caught._lost


EXPERIMENT = ["experiment", "phase2", "small", "--seeds", "3", "--episodes", "3",
              "--eval-episodes", "3", "--workers", "2", "--no-progress"]


def test_experiment_ctrl_c_at_several_moments_then_resume(tmp_path: Path) -> None:
    out = tmp_path / "exp"
    args = [*EXPERIMENT, "--out", str(out)]
    assert_clean(interrupt(args, tmp_path, importing))
    assert not out.exists()  # stopped before any job finished: no empty folder
    assert_clean(interrupt(args, tmp_path, workers_started(2), presses=2))
    assert_clean(interrupt([*args, "--force"], tmp_path, results_in(out)))
    finished = {p: p.stat().st_mtime_ns for p in out.glob("jobs/*/result.json")}
    assert finished and not (out / "summary.json").exists()
    refused = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    resumed = subprocess.run([*CLI, *args, "--resume"], capture_output=True, text=True,
                             timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert {p: p.stat().st_mtime_ns for p in finished} == finished  # not run again
    summary = json.loads((out / "summary.json").read_text())
    assert all(r["seeds"] == 3 for r in summary["rows"].values())
    assert "--resume" not in (out / "results.md").read_text()


def test_pool_workers_die_with_a_killed_command(tmp_path: Path) -> None:
    """kill -9 leaves no worker behind (nor one still starting): nothing to clean up."""
    proc = subprocess.Popen([*CLI, *EXPERIMENT, "--out", str(tmp_path / "exp")], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not workers_started(2)(proc):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    kids = psutil.Process(proc.pid).children(recursive=True)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + EXIT_TIMEOUT_S
    while any(_running(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(_running(k) for k in kids)


def _running(process: psutil.Process) -> bool:
    try:
        return process.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


SWEEP = '''
[sweep]
name = "slow"
world = "small"
seeds = 2
pursuers = "learning"
train_episodes = 3
eval_episodes = 2

[grid]
"sensor.range_sigma_m" = [0.1, 0.4, 0.8]
'''


def test_sweep_ctrl_c_at_several_moments_then_resume(tmp_path: Path) -> None:
    spec = tmp_path / "slow.toml"
    spec.write_text(SWEEP)
    out = tmp_path / "sweep"
    args = ["sweep", str(spec), "--out", str(out), "--no-progress"]
    assert_clean(interrupt(args, tmp_path, workers_started(2), presses=2))
    assert_clean(interrupt([*args, "--force"], tmp_path, results_in(out)))
    done = len(list(out.glob("jobs/*/result.json")))
    assert 1 <= done < 6
    resumed = subprocess.run([*CLI, *args, "--resume"], capture_output=True, text=True,
                             timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["jobs"] == 6 and all(r["episodes"] == 4 for r in summary["rows"])


def test_ray_ctrl_c_cancels_the_tasks_and_stops_ray(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason='Ray is an optional extra: pip install "robopursuit[ray]"')
    spec = tmp_path / "slow.toml"
    spec.write_text(SWEEP)
    out = tmp_path / "sweep"
    result = interrupt(["sweep", str(spec), "--out", str(out), "--no-progress", "--backend",
                        "ray"], tmp_path, results_in(out))
    assert_clean(result)
    assert list(out.glob("jobs/*/result.json"))
