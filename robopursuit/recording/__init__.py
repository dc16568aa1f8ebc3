"""Recording: the loop's `StepRecord`s → a Rerun recording (``.rrd``), observed, never changed.

A `Recorder` watches a simulation from outside: ``start_episode(seed)``, then
``log_step(record)`` for the record of every step (including step 0, right after reset),
then ``close()``. It logs to its own explicit ``rr.RecordingStream`` (never the global
one), so it can sit beside other recordings in one process. This package is the only
place that imports rerun. Two rooms:

* `robopursuit.recording.stream`: the stream's lifecycle: opening a file and/or a viewer
  with the default blueprint, flushing, closing, checking that the file is complete
  (`Recorder`, `default_blueprint`, `finish_recording_file`);
* `robopursuit.recording.entities`: what is logged, and under which entity path
  (`EntityLog`; its module docstring lists every path and timeline).

The viewer as a process (opening, serving, stopping it) is `robopursuit.viewer`; its
names are re-exported here.
"""

from __future__ import annotations

from robopursuit.recording.entities import EntityLog
from robopursuit.recording.stream import (
    APPLICATION_ID,
    ARENA_BACKGROUND_RGB,
    Recorder,
    default_blueprint,
    finish_recording_file,
    incomplete_name,
)
from robopursuit.rendering import has_display
from robopursuit.viewer import (
    RecordingError,
    ServedViewer,
    check_ports_free,
    check_recording,
    open_native_viewer,
    rerun_command,
    serve_web_viewer,
    web_viewer_url,
)

__all__ = [
    "APPLICATION_ID",
    "ARENA_BACKGROUND_RGB",
    "EntityLog",
    "Recorder",
    "RecordingError",
    "ServedViewer",
    "check_ports_free",
    "check_recording",
    "default_blueprint",
    "finish_recording_file",
    "has_display",
    "incomplete_name",
    "open_native_viewer",
    "rerun_command",
    "serve_web_viewer",
    "web_viewer_url",
]
