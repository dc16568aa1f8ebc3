"""Recording: the stream's lifecycle: open a file and/or a viewer, flush, close, check.

A `Recorder` opens an explicit ``rr.RecordingStream`` (never the global one) to a
``.rrd`` file and/or a spawned viewer with the default blueprint (`Recorder.open`),
sends what its `EntityLog` buffered every `flush_every` steps or `flush_interval_s`
seconds, and on `close` (also from ``with``, so an interrupted run still ends its file)
flushes, disconnects and checks that the file is complete (`finish_recording_file`: an
incomplete one is renamed ``NAME.incomplete.rrd``). What each step logs, and where, is
`robopursuit.recording.entities`.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.encodings import TextLogColumn

from robopursuit.recording.entities import EntityLog
from robopursuit.rendering import BACKGROUND_RGB, has_display
from robopursuit.viewer import RecordingError, free_port, rerun_command

if TYPE_CHECKING:
    from robopursuit.simulation import EpisodeResult, Simulation, StepRecord
    from robopursuit.world import World

APPLICATION_ID = "robopursuit"
#: Background of the arena views (the frames' background).
ARENA_BACKGROUND_RGB = BACKGROUND_RGB


class Recorder:
    """Logs a world's step records to a Rerun recording stream.

    Args:
        world: the world every logged record comes from.
        stream: an explicit recording stream with its sinks set (see `Recorder.open` for
            the usual file/viewer setup).
        flush_every: steps buffered before they are sent to the stream.
        flush_interval_s: also send once this much wall-clock time has passed since the
            last send (None: only by count; `open` sets it for a live viewer).
        trail_s: how many seconds of trail the default blueprint shows.

    Use it as a context manager (``with Recorder.open(world, path) as rec:``) so the file
    is complete even when the run is interrupted.
    """

    def __init__(self, world: World, stream: rr.RecordingStream, *, flush_every: int = 1024,
                 flush_interval_s: float | None = None, trail_s: float = 20.0) -> None:
        self.world = world
        self.stream = stream
        self.flush_every = max(1, int(flush_every))
        self.flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.trail_s = trail_s
        self.steps_logged = 0  #: records logged so far
        self._closed = False
        #: The ``.rrd`` file written (set by `open`): `close` checks that it is complete.
        self.path: Path | None = None
        stream.set_log_time_enabled(False)
        #: What is logged, and where (the static scene is logged now).
        self.entities = EntityLog(world, stream, capacity=min(self.flush_every, 1024))
        self.names = self.entities.names
        self.colors = self.entities.colors
        self.radii_m = self.entities.radii_m
        self.dt_s = self.entities.dt_s
        self.entities.log_static()

    @property
    def episodes(self) -> int:
        """Episodes started so far."""
        return self.entities.episodes

    # -- construction -----------------------------------------------------------------

    @classmethod
    def open(cls, world: World, path: str | Path | None = None, *, spawn: bool = False,
             recording_id: str | None = None, **kwargs: float) -> Recorder:
        """A recorder writing to `path` and/or a freshly spawned viewer, with the blueprint.

        Args:
            world: the world.
            path: the ``.rrd`` file to write (None: no file).
            spawn: also open the native viewer; requires a display (`has_display`).
            recording_id: Rerun recording id (default: a random one).
            **kwargs: passed to `Recorder` (``flush_every``, ``flush_interval_s``,
                ``trail_s``).

        Raises:
            RecordingError: nothing to record to, no display for `spawn`, or a path
                that cannot be written.
        """
        if path is None and not spawn:
            raise RecordingError("nothing to record to: give a file, or spawn a viewer")
        if spawn and not has_display():
            raise RecordingError("no display (DISPLAY and WAYLAND_DISPLAY are unset): cannot "
                                 "open the viewer")
        sinks: list[object] = []
        if path is not None:
            sinks.append(_file_sink(Path(path)))
        # The recorder batches steps itself; Rerun's own batcher would only re-batch them.
        stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id,
                                    batcher_config=rr.ChunkBatcherConfig.NEVER())
        trail_s = float(kwargs.get("trail_s", 20.0))
        blueprint = default_blueprint(world, trail_s=trail_s)
        if spawn:
            port = free_port()
            command = rerun_command()
            try:
                rr.spawn(port=port, connect=False, recording=stream,
                         executable_path=command[0] if len(command) == 1 else None)
            except Exception as exc:  # a broken viewer must not lose the file recording
                raise RecordingError(f"could not start the Rerun viewer: {exc}") from exc
            sinks.insert(0, rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
        try:
            stream.set_sinks(*sinks, default_blueprint=blueprint)  # type: ignore[arg-type]
        except RuntimeError as exc:  # Rerun's "Failed to create file: ..."
            raise RecordingError(f"{path}: {exc}") from None
        if spawn:
            kwargs.setdefault("flush_interval_s", 0.5)  # a live viewer sees steps as they come
        recorder = cls(world, stream, **kwargs)  # type: ignore[arg-type]
        recorder.path = None if path is None else Path(path)
        return recorder

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- logging ----------------------------------------------------------------------

    def start_episode(self, seed: int | None = None, index: int | None = None,
                      note: str | None = None) -> None:
        """Mark the start of a new episode; the next record logged is its step 0.

        Args:
            seed: the episode's seed (shown in the event log).
            index: the episode's number on the ``episode`` timeline and in the event log
                (default: the previous number + 1, from 0). ``train --record-every N``
                passes the training episode, so a recording of episodes 0, N, 2N, ...
                is numbered like ``metrics.csv``. Numbers should increase through a file.
            note: appended to the "episode starts" event (e.g. "training, ε = 0.05").
        """
        self.entities.start_episode(seed, index=index, note=note)

    def log_step(self, record: StepRecord) -> None:
        """Buffer one step's record (sent to the stream every `flush_every` steps).

        A record with ``step == 0`` that does not directly follow `start_episode` starts a
        new episode by itself, so a caller that only logs records still gets episodes.
        """
        if self._closed:
            raise RecordingError("the recorder is closed")
        self.entities.log_step(record)
        self.steps_logged += 1
        if self.entities.buffered() >= self.flush_every or (
                self.flush_interval_s is not None
                and time.monotonic() - self._last_flush >= self.flush_interval_s):
            self.flush()

    # -- sending ----------------------------------------------------------------------

    def flush(self) -> None:
        """Send every buffered step to the stream (cheap when nothing is buffered)."""
        self._last_flush = time.monotonic()
        b = self.entities.take()
        if b is not None:
            self.entities.send(b)

    def close(self) -> None:
        """Send what is buffered and close the stream (the file gets its footer), then
        check that the file (`path`) is complete.

        Raises:
            RecordingError: the file could not be written to its end (a full disk, a
                file-size limit): it is renamed ``NAME.incomplete.rrd`` (see
                `finish_recording_file`), and the message says so.
        """
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
        finally:
            # Bounded. A sink that failed (a viewer that went away, a file that could not
            # be written) makes this raise; which one it was, the file's check tells.
            sink_error: RuntimeError | None = None
            try:
                self.stream.flush(timeout_sec=10.0)
            except RuntimeError as exc:
                sink_error = exc
            self.stream.disconnect()
            if self.path is not None:
                finish_recording_file(self.path)
            if sink_error is not None:
                what = ("; the file recording is complete all the same"
                        if self.path is not None else "")
                print(f"robopursuit: the Rerun viewer is gone ({sink_error}){what}",
                      file=sys.stderr)

    # -- convenience ------------------------------------------------------------------

    def record_episode(self, sim: Simulation, seed: int | None = None,
                       index: int | None = None, note: str | None = None) -> EpisodeResult:
        """Play one episode of `sim` like ``sim.run_episode(seed)``, logging every step.

        The simulation is driven exactly as ``run_episode`` drives it (the recorder only
        reads the records), so a recorded episode has the same outcome, and learners
        learn the same, as an unrecorded one. `index` and `note`: see `start_episode`.
        """
        rec = sim.reset(seed)
        self.start_episode(sim.seed, index=index, note=note)
        self.log_step(rec)
        while not rec.done:
            rec = sim.step()
            self.log_step(rec)
        return sim.result()


def _file_sink(p: Path) -> rr.FileSink:
    """A file sink for `p`, checked writable now, before any work (Rerun would only fail
    when its sink opens).

    Raises:
        RecordingError: not a ``.rrd`` name, no such folder, a folder, or not writable.
    """
    if p.suffix != ".rrd":
        raise RecordingError(f"{p}: a recording file name must end in .rrd")
    if not p.parent.is_dir():
        raise RecordingError(f"{p}: the folder {p.parent} does not exist")
    if p.is_dir():
        raise RecordingError(f"{p}: is a folder, not a file")
    try:
        with p.open("ab"):
            pass
    except OSError as exc:
        raise RecordingError(f"{p}: cannot be written ({exc.strerror or exc})") from None
    return rr.FileSink(str(p))


def incomplete_name(path: Path) -> Path:
    """Where `finish_recording_file` moves an incomplete ``NAME.rrd``:
    ``NAME.incomplete.rrd`` beside it."""
    return path.with_name(f"{path.stem}.incomplete.rrd")


def finish_recording_file(path: str | Path) -> None:
    """Check that a closed recording file is complete, or name it as incomplete.

    Rerun writes the file from a thread of its own; when a write fails (a full disk:
    "No space left on device"; a file-size limit) that thread stops and the file ends
    without its footer, which ``RrdReader(path).store()`` and ``rerun rrd verify``
    refuse. Such a file is renamed `incomplete_name` (what was written can still be read
    with ``RrdReader(p).stream()``), so that no complete-looking ``NAME.rrd`` is left.

    Raises:
        RecordingError: naming the file, the renamed file and the free space left.
    """
    from rerun.chunk import RrdReader

    path = Path(path)
    try:
        with warnings.catch_warnings():  # "no footer" also warns; the error says it
            warnings.simplefilter("ignore")
            RrdReader(path).store()  # reads the footer's manifest only (~10 ms)
        return
    except Exception:  # any failure to read it back: not a complete recording
        pass
    try:
        free = os.statvfs(path.parent)
        space = f"{free.f_bavail * free.f_frsize:,} bytes free on its file system"
    except OSError:
        space = "free space unknown"
    moved = incomplete_name(path)
    try:
        os.replace(path, moved)
        kept = f"what was written is kept as {moved}"
    except OSError:
        path.unlink(missing_ok=True)
        kept = "it was removed"
    raise RecordingError(f"{path}: the recording is incomplete: it could not be written to "
                         f"its end ({space}: a full disk, or a file-size limit?); {kept}")


# -- blueprint ---------------------------------------------------------------------------


def default_blueprint(world: World, trail_s: float = 20.0) -> rrb.Blueprint:
    """The layout saved into every recording.

    Left: one arena tab per observer (the arena, pellets, robots with trails and
    behaviors, and that observer's beliefs and sensor rays). Right: the score, the
    rewards, Q-values and TD errors, and the event log.
    """
    names = [r.name for r in world.robots]
    arena = world.arena
    margin = 0.5
    bounds = rrb.VisualBounds2D(x_range=[-margin, arena.width_m + margin],
                                y_range=[-margin, arena.height_m + margin])
    trail_steps = max(1, round(trail_s / world.physics.control_dt_s))
    trail = rrb.VisibleTimeRanges([
        rrb.VisibleTimeRange("step", start=rrb.TimeRangeBoundary.cursor_relative(
            seq=-trail_steps), end=rrb.TimeRangeBoundary.cursor_relative()),
        rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.cursor_relative(
            seconds=-trail_s), end=rrb.TimeRangeBoundary.cursor_relative()),
    ])
    overrides = {f"/world/robots/{n}/trail": trail for n in names}
    tabs = [rrb.Spatial2DView(
        origin="/", name=f"{obs} believes",
        contents=["+ /world", "+ /world/arena/**", "+ /world/pellets", "+ /world/power_pellets",
                  "+ /world/robots/**", f"+ /world/beliefs/{obs}/**", f"+ /world/rays/{obs}/**"],
        visual_bounds=bounds, overrides=overrides, background=ARENA_BACKGROUND_RGB)
        for obs in names]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(*tabs, name="Arena"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/metrics/score", name="Score"),
                rrb.TimeSeriesView(origin="/metrics/reward", name="Rewards"),
                rrb.TimeSeriesView(origin="/metrics", name="Q-values and TD error",
                                   contents=["+ /metrics/q/**", "+ /metrics/td_error/**"]),
                rrb.TextLogView(origin="/log", name="Events", columns=rrb.TextLogColumns(
                    text_log_columns=[TextLogColumn("LogLevel"), TextLogColumn("Body"),
                                      TextLogColumn("EntityPath", visible=False)])),
                row_shares=[2, 2, 2, 3]),
            column_shares=[3, 2]),
        rrb.TimePanel(timeline="step"),
        collapse_panels=True)


__all__ = ["APPLICATION_ID", "ARENA_BACKGROUND_RGB", "Recorder", "default_blueprint",
           "finish_recording_file", "incomplete_name"]
