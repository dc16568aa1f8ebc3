"""What an env shows: its ``render()`` frames and its ``record`` file.

pygame (frames, windows) and rerun (recordings) are imported only when something is
drawn or recorded.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from robopursuit.recording import Recorder
    from robopursuit.rendering import HumanRenderer
    from robopursuit.simulation import StepRecord
    from robopursuit.world import World

#: Edge in pixels of the longer side of a rendered frame.
FRAME_SIZE_PX = 480


def open_recording(world: World, path: str | Path | None, overwrite: bool = False
                   ) -> Recorder | None:
    """The `record` option of every env: a `recording.Recorder` writing to `path` (rerun
    is imported only then), or None.

    The env starts an episode in it at each reset and logs the record of every control
    step, as ``robopursuit run --record`` does; the behavior a caller chooses is in the
    records' decisions, so the recording shows it. ``close()`` finishes the file. A file
    that exists is refused unless `overwrite` (the env's ``record_overwrite=True``), as
    ``robopursuit run --record`` refuses one without ``--force``.

    Raises:
        RecordingError: for a path that exists (without `overwrite`), or that is not a
            writable ``.rrd`` file.
    """
    if path is None:
        return None
    from robopursuit.recording import Recorder, RecordingError

    if not overwrite and Path(path).exists():
        raise RecordingError(f"record: {path} exists; pass record_overwrite=True to replace "
                             "it, or choose another file name")

    return Recorder.open(world, path)


def render_fps(world: World, hold_steps: int = 1) -> float:
    """Frames per simulated second when one frame is drawn per `step` of `hold_steps`
    control steps (what ``metadata["render_fps"]`` says, so that a video of the frames,
    e.g. gymnasium's `RecordVideo`, plays in real time)."""
    return 1.0 / (world.physics.control_dt_s * hold_steps)


def draw_scene(world: World, record: StepRecord, mode: str, window: HumanRenderer | None, *,
               fps: float, title: str, beliefs_of: int | None = None
               ) -> tuple[np.ndarray | None, HumanRenderer | None]:
    """What the adapters' ``render()`` draws, for both render modes.

    ``rgb_array``: returns the (H, W, 3) uint8 frame. ``human``: draws it into `window`,
    opening one on first use. pygame is imported only here, when something is drawn.

    Returns:
        (frame or None, the window to keep for the next call).
    """
    if mode == "human":
        if window is None:
            from robopursuit.rendering import HumanRenderer

            window = HumanRenderer(world, size=FRAME_SIZE_PX, fps=fps, title=title)
        window.render(record, beliefs_of=beliefs_of)
        return None, window
    from robopursuit.rendering import render_frame

    return render_frame(world, record, size=FRAME_SIZE_PX, beliefs_of=beliefs_of), window


__all__ = ["FRAME_SIZE_PX", "draw_scene", "open_recording", "render_fps"]
