"""Job runner: the jobs of `experiment` and `sweep`, in this process, a local process pool,
or as Ray tasks, with the same results from each.

Input: `Job`s (a key naming the job, a plain-dict config and a seed) and the job function,
a picklable top-level function ``fn(config, seed) -> dict`` (`experiments.run_job`).
Output: every job's result, in job order; each is handed to ``on_result`` and saved to a
`ResultStore` in the main process as soon as it finishes, so an interrupted run resumes
without redoing finished jobs, and a job's files are written on this machine, not on the
node that ran it.

Interrupts (STYLE rule 18). Ctrl-C reaches the whole process group: this process, the
pool's workers and the processes of a local Ray instance. Pool workers are started with
SIGINT ignored and Ray's processes with it blocked, so they never print a traceback of
their own; this process then stops them (pool workers: SIGTERM, SIGKILL after
`STOP_TIMEOUT_S`; Ray tasks: ``ray.cancel(force=True)`` on a cluster, a local instance
shut down) and raises
`KeyboardInterrupt`. A second Ctrl-C during that clean-up is held until it is done, and
pool workers die with this process even if it is killed (``PR_SET_PDEATHSIG``), so no
process is left behind. A Ctrl-C while a local Ray instance starts takes effect once it
has started (Ray's start-up cannot be interrupted cleanly).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from robopursuit import interrupts
from robopursuit.files import read_json_object, write_json_atomic

if TYPE_CHECKING:  # the pool's modules load when a pool runs (the CLI starts without them)
    from multiprocessing.connection import Connection

BACKENDS = ("local", "ray")
#: Seconds to wait for a Ray cluster's address to accept a connection before giving up
#: (Ray itself retries for minutes).
RAY_CONNECT_TIMEOUT_S = 10.0
#: Seconds a pool worker gets to exit after SIGTERM before it is killed.
STOP_TIMEOUT_S = 5.0
#: Seconds between checks of an interrupt or a dead worker while waiting for results.
POLL_S = 0.5
RAY_EXTRA = 'pip install "robopursuit[ray]"'

JobFn = Callable[[dict, int], dict]


class BackendError(ValueError):
    """A backend that cannot be used: Ray not installed, a cluster that does not answer
    (CLI exit status 2)."""


class OutputError(ValueError):
    """A results folder that cannot be used: a file, not writable, holding results that
    are not to be overwritten, or nothing to resume (CLI exit status 2)."""


class JobError(RuntimeError):
    """A job failed; the message names the job and carries its error (or traceback)."""


@dataclass(frozen=True)
class Job:
    """One unit of work: ``fn(config, seed)``.

    Attributes:
        key: unique name of the job in its run (a directory name: letters, digits, ``-_.``).
        config: the job's config, plain and picklable; it must hold everything the job
            reads (see `experiments.portable_config`: a Ray node has no head-node files).
        seed: the job seed.
    """

    key: str
    config: dict[str, Any]
    seed: int


class ResultStore:
    """Finished jobs' results on disk: ``<root>/<key>/result.json``, written atomically."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, key: str) -> Path:
        """The result file of job `key`."""
        return self.root / key / "result.json"

    def load(self, key: str) -> dict[str, Any] | None:
        """Job `key`'s saved result, or None if it has none (or a torn one)."""
        try:
            return json.loads(self.path(key).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    def save(self, key: str, result: dict[str, Any]) -> None:
        """Save job `key`'s result (temporary file, then rename: never half a file)."""
        write_json_atomic(self.path(key), result)


@contextmanager
def results_folder(out: str | Path, request: dict[str, Any], *, request_file: str,
                   same: Sequence[str], resume: bool = False, force: bool = False
                   ) -> Iterator[ResultStore]:
    """Prepare the results folder `out` of a run, before any work, and yield its store.

    A fresh run needs a new or empty folder (or `force`: the folder of an earlier run,
    whose ``jobs/`` is then cleared); `resume` needs the folder of the same run (the
    `same` keys of its saved request equal `request`'s). The folder is created and
    `request` written to ``request_file`` in it, which checks that it is writable. If
    the block fails or is interrupted before any job finished, what this created is
    removed again (no empty folder is left behind); otherwise the finished jobs stay for
    ``--resume``.

    Raises:
        OutputError: naming the folder and what is wrong, and what would be right.
    """
    out = Path(out)
    request_path = out / request_file
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: is a file, not a folder; choose another --out")
    if resume:
        saved = _saved_request(request_path)
        mine = normalized(request)
        for key in same:
            if saved.get(key) != mine.get(key):
                raise OutputError(f"--out {out}: cannot resume: {key} was {saved.get(key)!r}, "
                                  f"now {mine.get(key)!r} (resume with the same command, or "
                                  "start afresh with --force)")
    elif out.is_dir() and any(out.iterdir()):
        if not force:
            raise OutputError(f"--out {out} already holds results; --force overwrites them, "
                              "--resume continues an interrupted run, or choose another --out")
        if not request_path.exists():
            raise OutputError(f"--out {out}: not a results folder of this command (no "
                              f"{request_file}); --force only overwrites one; choose "
                              "another --out")
        shutil.rmtree(out / "jobs", ignore_errors=True)
    created = _first_missing(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(request_path, request)
    except OSError as exc:
        if created is not None:
            shutil.rmtree(created, ignore_errors=True)
        raise OutputError(f"--out {out}: cannot write there ({exc.strerror or exc}); "
                          "choose a folder you can write") from None
    store = ResultStore(out / "jobs")
    try:
        yield store
    except BaseException:
        if created is not None and not any(store.root.glob("*/result.json")):
            shutil.rmtree(created, ignore_errors=True)
        raise


def _saved_request(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise OutputError(f"--out {path.parent}: nothing to resume (no {path.name})")
    try:
        return read_json_object(path, "run request")
    except ValueError as exc:
        raise OutputError(f"{exc}; start afresh with --force") from None


def _first_missing(path: Path) -> Path | None:
    """The outermost folder of `path` that does not exist yet (what mkdir -p creates)."""
    missing = None
    for p in (path, *path.parents):
        if p.exists():
            break
        missing = p
    return missing


def normalized(result: dict[str, Any]) -> dict[str, Any]:
    """`result` as it reads back from a `ResultStore` (tuples become lists): a fresh and a
    resumed run then summarize identical values."""
    return json.loads(json.dumps(result))


def run_jobs(jobs: Sequence[Job], fn: JobFn, *, backend: str = "local", workers: int = 2,
             address: str | None = None, store: ResultStore | None = None,
             on_result: Callable[[Job, dict[str, Any]], None] | None = None,
             progress: bool = True, desc: str = "jobs",
             check: Callable[[Job, Any], str | None] | None = None) -> list[dict[str, Any]]:
    """Run `jobs` and return their results in job order.

    Args:
        jobs: the jobs (keys unique).
        fn: the job function, picklable (a module-level function).
        backend: ``local`` (this process when `workers` is 1, else a process pool) or
            ``ray`` (tasks on the cluster at `address`, or on a local Ray instance).
        workers: processes of the local backend.
        address: Ray cluster address ``HOST:PORT`` (None: start a local Ray instance).
        store: where finished results are saved; jobs with a saved result are not run
            again (resume).
        on_result: called in this process with each new result, before it is saved (the
            caller writes the job's files; a job counts as done once its result is saved).
        progress: show a tqdm bar over jobs on stderr.
        desc: the bar's label.
        check: ``check(job, saved)``: what makes a result found in `store` not one of
            `job`'s (a file edited by hand), or None; such a result is refused, not used.

    Raises:
        OutputError: a saved result that `check` refuses, naming its file.
        JobError: a job failed (the others are stopped).
        BackendError: Ray not installed, or `address` not answering.
        KeyboardInterrupt: Ctrl-C; workers and tasks are stopped first.
    """
    from tqdm import tqdm

    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r}; backends are {', '.join(BACKENDS)}")
    keys = [job.key for job in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("job keys must be unique")
    results: dict[str, dict[str, Any]] = {}
    if store is not None:
        for job in jobs:
            saved = store.load(job.key)
            if saved is None:
                continue
            problem = check(job, saved) if check is not None else None
            if problem is not None:
                raise OutputError(f"{store.path(job.key)}: not a result of job {job.key} "
                                  f"({problem}); remove it to run the job again, or start "
                                  "afresh with --force")
            results[job.key] = saved
    pending = [job for job in jobs if job.key not in results]
    bar = tqdm(total=len(jobs), initial=len(results), file=sys.stderr, disable=not progress,
               desc=desc, unit="job", dynamic_ncols=True)

    def deliver(job: Job, result: dict[str, Any]) -> None:
        result = normalized(result)
        with deferred_interrupts():  # a job's files are whole, or it is not done
            if on_result is not None:
                on_result(job, result)
            if store is not None:
                store.save(job.key, result)
        results[job.key] = result
        bar.update(1)

    try:
        if pending and backend == "ray":
            _run_ray(pending, fn, address, deliver)
        elif pending and workers > 1 and len(pending) > 1:
            _run_pool(pending, fn, workers, deliver)
        else:  # here, one job after the other
            for job in pending:
                deliver(job, _checked(job, *_call(fn, job.config, job.seed)))
    finally:
        bar.close()
    return [results[key] for key in keys]


# -- interrupts ----------------------------------------------------------------------------


@contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold Ctrl-C (and SIGTERM, when the command line handles it) until the block ends,
    then raise `KeyboardInterrupt` (a SIGTERM noted for the exit status:
    `interrupts.note_signal`).

    Outside the main thread this does nothing (signals are the main thread's). A process
    started inside the block does *not* inherit the blocked SIGINT (multiprocessing's
    spawn starts its children with an empty signal mask): start it under
    `ignoring_interrupts` so that a Ctrl-C to the process group cannot reach it.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    held = {signal.SIGINT}
    if callable(signal.getsignal(signal.SIGTERM)):  # a handler of Python code's: hold it too
        held.add(signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: caught.append(signum))
                for s in held}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a held signal lands in `caught`
        for s, handler in previous.items():
            signal.signal(s, handler)
        if caught:
            interrupts.note_signal(caught[-1])
            raise KeyboardInterrupt


@contextmanager
def ignoring_interrupts() -> Iterator[None]:
    """SIGINT ignored for the block: processes started in it inherit the ignored
    disposition (it survives fork and exec, unlike the signal mask), so a Ctrl-C to the
    process group cannot interrupt their interpreter's start-up with a traceback of its
    own; this process stops them itself. Keep the block short: a Ctrl-C during it is
    lost. Outside the main thread this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


# -- the job call, shared by every backend --------------------------------------------------


def _call(fn: JobFn, config: dict, seed: int) -> tuple[str, Any]:
    """``fn(config, seed)`` with errors as text: not every exception pickles back from a
    worker, and a bug's traceback is what its report needs."""
    try:
        return "ok", fn(config, seed)
    except ValueError as exc:  # bad input (WorldError, ExperimentError, ...): its message
        return "error", f"{type(exc).__name__}: {exc}"
    except Exception:
        return "error", traceback.format_exc()


def _checked(job: Job, status: str, value: Any) -> dict[str, Any]:
    if status != "ok":
        raise JobError(f"job {job.key} (seed {job.seed}) failed: {value}")
    return value


# -- local process pool ----------------------------------------------------------------------


@dataclass
class _Worker:
    process: Any  # multiprocessing.context.SpawnProcess
    conn: Connection
    job: Job | None = None


def _die_with_parent() -> None:
    """Linux: have the kernel kill this process when its parent dies (even by SIGKILL)."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            PR_SET_PDEATHSIG = 1
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass


def _worker_main(conn: Connection, fn: JobFn, parent: int) -> None:
    """A pool worker of process `parent`: run the jobs it sends until it sends None (or
    goes away)."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    if os.getppid() != parent:  # it died while this one started: no one to work for
        return
    while True:
        try:
            message = conn.recv()
        except EOFError:
            return
        if message is None:
            return
        config, seed = message
        conn.send(_call(fn, config, seed))


def _run_pool(jobs: Sequence[Job], fn: JobFn, workers: int,
              deliver: Callable[[Job, dict[str, Any]], None]) -> None:
    """The jobs on `workers` spawned processes, one job at a time each, in `jobs` order."""
    import multiprocessing
    from multiprocessing.connection import wait

    ctx = multiprocessing.get_context("spawn")  # no fork of a parent that has threads
    queue = deque(jobs)
    pool: list[_Worker] = []
    try:
        with deferred_interrupts():
            for _ in range(min(workers, len(jobs))):
                parent, child = ctx.Pipe()
                process = ctx.Process(target=_worker_main, args=(child, fn, os.getpid()),
                                      daemon=True)
                with ignoring_interrupts():
                    process.start()
                child.close()
                pool.append(_Worker(process, parent))
        for worker in pool:
            _dispatch(worker, queue)
        while any(w.job is not None for w in pool):
            busy = [w for w in pool if w.job is not None]
            ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy], POLL_S)
            for worker in busy:
                job = worker.job
                assert job is not None
                if worker.conn in ready or (worker.process.sentinel in ready
                                            and worker.conn.poll()):
                    try:
                        status, value = worker.conn.recv()
                    except EOFError:
                        status, value = "error", "the worker process ended"
                    worker.job = None
                    deliver(job, _checked(job, status, value))
                    _dispatch(worker, queue)
                elif worker.process.sentinel in ready:
                    raise JobError(f"job {job.key} (seed {job.seed}) failed: its worker "
                                   f"process died (exit code {worker.process.exitcode})")
    finally:
        with deferred_interrupts():
            _stop(pool)


def _dispatch(worker: _Worker, queue: deque[Job]) -> None:
    """Send the worker the next job, or tell it to stop."""
    if queue:
        worker.job = queue.popleft()
        worker.conn.send((worker.job.config, worker.job.seed))
    else:
        worker.job = None
        with suppress(OSError):  # it is gone already
            worker.conn.send(None)


def _stop(pool: Sequence[_Worker]) -> None:
    """End every worker: those still running get SIGTERM, then SIGKILL; all are joined."""
    for worker in pool:
        if worker.job is not None and worker.process.is_alive():
            worker.process.terminate()
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for worker in pool:
        worker.process.join(max(0.0, deadline - time.monotonic()))
    for worker in pool:
        if worker.process.is_alive():
            worker.process.kill()
            worker.process.join()
        worker.conn.close()


# -- Ray ---------------------------------------------------------------------------------------


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise BackendError(f"the ray backend needs Ray: {RAY_EXTRA}") from None
    return ray


def check_address(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Whether something answers at a Ray address ``HOST:PORT`` (or ``ray://HOST:PORT``).

    Raises:
        BackendError: a malformed address, or no connection within `timeout_s`.
    """
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise BackendError(f"--address {address!r}: expected HOST:PORT, e.g. 10.0.0.5:6379 "
                           "(the head node's GCS port, 6379 by default)")
    import socket

    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise BackendError(f"--address {address}: no Ray cluster answers there within "
                           f"{timeout_s:g} s ({exc.strerror or exc}); is `ray start --head` "
                           "running on that host, and is the port open?") from None


def ray_runtime_env(address: str | None) -> dict[str, Any]:
    """What a Ray worker needs to run a job besides its config (which carries the world
    file's content): on a cluster, this package's code, shipped with the tasks (the nodes
    need its dependencies installed, not robopursuit itself). A local Ray instance's
    workers import it from this machine, as this process does (and reuse its compiled
    numba kernels, which a shipped copy would compile again)."""
    if not address:
        return {}
    package = Path(__file__).resolve().parent
    return {"py_modules": [str(package)], "excludes": ["__pycache__", "*.pyc"]}


def _run_ray(jobs: Sequence[Job], fn: JobFn, address: str | None,
             deliver: Callable[[Job, dict[str, Any]], None]) -> None:
    """The jobs as Ray tasks, on the cluster at `address` or on a local Ray instance."""
    ray = _import_ray()
    if address:
        check_address(address)
    started_here = not ray.is_initialized()
    pending: dict[Any, Job] = {}
    try:
        if started_here:
            with deferred_interrupts():  # Ray's processes start with SIGINT blocked
                try:
                    ray.init(address=address, include_dashboard=False, log_to_driver=False,
                             runtime_env=ray_runtime_env(address))
                except (ConnectionError, RuntimeError) as exc:
                    where = f"--address {address}" if address else "a local Ray instance"
                    raise BackendError(f"{where}: Ray did not start ({exc})") from None
        task = ray.remote(_call)
        pending = {task.remote(fn, job.config, job.seed): job for job in jobs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
            for ref in done:
                job = pending.pop(ref)
                try:
                    status, value = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the task's worker or node died
                    status, value = "error", f"{type(exc).__name__}: {exc}"
                deliver(job, _checked(job, status, value))
    finally:
        with deferred_interrupts():
            if address:
                # On a cluster that outlives this command, unfinished tasks must be
                # cancelled. A local instance is shut down instead, which ends its workers:
                # force-cancelling a task that is just finishing can trip a fatal check in
                # Ray's own task manager ("Tried to complete task that was not pending",
                # seen with ray 2.61), which kills this process.
                for ref in pending:
                    ray.cancel(ref, force=True)
            if started_here and ray.is_initialized():
                ray.shutdown()


__all__ = [
    "BACKENDS",
    "RAY_CONNECT_TIMEOUT_S",
    "BackendError",
    "Job",
    "JobError",
    "OutputError",
    "ResultStore",
    "check_address",
    "deferred_interrupts",
    "normalized",
    "ray_runtime_env",
    "results_folder",
    "run_jobs",
]
