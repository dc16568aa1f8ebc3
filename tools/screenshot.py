"""Screenshot of a recording in the Rerun web viewer, taken headless (for the README and the docs).

Records the first `--steps` steps of one episode, serves the file with the web viewer
bundled in rerun-sdk (`robopursuit.recording.serve_web_viewer`), loads the page in headless
Chromium (software WebGL through SwiftShader) over the DevTools protocol, waits for the
viewer to draw, and saves a PNG.

Needs Debian's Chromium and the `websocket-client` package (neither is a dependency of
robopursuit)::

    apt-get install -y chromium && pip install websocket-client
    python tools/screenshot.py --out docs/recording.png

`--frame` instead saves a `rendering.render_frame` frame of the same step (no browser).
"""

from __future__ import annotations

import argparse
import base64
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

from robopursuit.recording import ARENA_BACKGROUND_RGB, Recorder, serve_web_viewer
from robopursuit.rendering import EVADER_RGB
from robopursuit.simulation import Simulation, StepRecord
from robopursuit.world import load_world

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync",
                  "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def record(world_name: str, seed: int, steps: int, estimator: str | None,
           path: Path) -> tuple[Simulation, StepRecord]:
    """Record the first `steps` steps of one episode to `path`; the last record."""
    world = load_world(world_name)
    sim = Simulation(world, seed=seed, estimator=estimator)
    with Recorder.open(world, path) as recorder:
        rec = sim.reset(seed)
        recorder.start_episode(seed)
        recorder.log_step(rec)
        while rec.step < steps and not rec.done:
            rec = sim.step()
            recorder.log_step(rec)
    return sim, rec


def _settled(a: bytes, b: bytes) -> bool:
    """True when two screenshots show the same page below the top bar (whose latency
    counter keeps changing) and that page shows the arena and the steps (its background
    colour and the evader's yellow are there; the welcome screen and a half-loaded
    recording lack one or the other). Under load the viewer ingests a file slowly and can
    stall for seconds, so equal frames alone are not enough."""
    import io

    import pygame

    pa, pb = (pygame.surfarray.array3d(pygame.image.load(io.BytesIO(x))) for x in (a, b))
    if pa.shape != pb.shape or not (pa[:, 40:] == pb[:, 40:]).all():
        return False
    arena = (pb == np.array(ARENA_BACKGROUND_RGB)).all(axis=-1)
    evader = (pb == np.array(EVADER_RGB)).all(axis=-1)
    return bool(arena.mean() > 0.05 and evader.sum() > 50)


def screenshot(url: str, out: Path, wait_s: float, width: int, height: int,
               max_wait_s: float = 300.0) -> None:
    """Load `url` in headless Chromium and save a PNG once the page stops changing.

    Waits at least `wait_s`, then compares screenshots 5 s apart until two agree (the
    viewer has loaded and drawn everything) or `max_wait_s` has passed.
    """
    import websocket  # websocket-client: only this tool needs it

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        sys.exit("no chromium on PATH: apt-get install -y chromium")
    port = _free_port()
    profile = tempfile.mkdtemp(prefix="robopursuit-chromium-")
    proc = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                             f"--window-size={width},{height}",
                             f"--remote-debugging-port={port}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=1) as r:
                    tabs = json.load(r)
                break
            except OSError:
                if time.monotonic() > deadline:
                    sys.exit("chromium did not open its DevTools port")
                time.sleep(0.2)
        page = next(t for t in tabs if t["type"] == "page")
        ws = websocket.create_connection(page["webSocketDebuggerUrl"], suppress_origin=True)
        counter = iter(range(1, 1 << 30))

        def call(method: str, **params: object) -> dict:
            msg_id = next(counter)
            ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
            while True:
                msg = json.loads(ws.recv())
                if msg.get("id") == msg_id:
                    return msg

        call("Emulation.setDeviceMetricsOverride", width=width, height=height,
             deviceScaleFactor=1, mobile=False)
        call("Page.navigate", url=url)
        start = time.monotonic()
        time.sleep(wait_s)  # the viewer (wasm) loads, decodes the file and draws
        shot = base64.b64decode(call("Page.captureScreenshot", format="png")["result"]["data"])
        while time.monotonic() - start < max_wait_s:
            time.sleep(5.0)
            previous, shot = shot, base64.b64decode(
                call("Page.captureScreenshot", format="png")["result"]["data"])
            if _settled(previous, shot):
                break
        out.write_bytes(shot)
        ws.close()
    finally:
        proc.terminate()
        proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--world", default="classic")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=120, help="steps to record")
    parser.add_argument("--estimator", default="grid")
    parser.add_argument("--out", type=Path, default=Path("docs/recording.png"))
    parser.add_argument("--wait", type=float, default=20.0,
                        help="least seconds to let the page draw (then until it settles)")
    parser.add_argument("--width", type=int, default=1600)
    parser.add_argument("--height", type=int, default=900)
    parser.add_argument("--frame", action="store_true",
                        help="save a render_frame frame instead of a viewer screenshot")
    args = parser.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "screenshot.rrd"
        sim, rec = record(args.world, args.seed, args.steps, args.estimator, path)
        if args.frame:
            import pygame

            from robopursuit.rendering import render_frame

            frame = render_frame(sim.world, rec, size=args.width, beliefs_of=0)
            pygame.image.save(pygame.surfarray.make_surface(frame.transpose(1, 0, 2)),
                              str(args.out))
        else:
            with serve_web_viewer(path, web_port=_free_port(), grpc_port=_free_port()) as viewer:
                screenshot(viewer.url, args.out, args.wait, args.width, args.height)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB): "
          f"{args.world}, seed {args.seed}, step {rec.step}, estimator {sim.estimator_name}")


if __name__ == "__main__":
    main()
