"""A storm of interrupts against pymunk: spaces built, stepped and freed while a one-shot
timer (SIGALRM, at a random moment of each cycle) interrupts them.

    python tests/interrupt_storm.py shield|plain|library|env-plain CYCLES

``shield``: the timer is handled by the command line's SIGINT handler
(`robopursuit.interrupts.on_interrupt`), ``plain`` by Python's own. ``library`` and
``env-plain`` storm a gymnasium env instead, as an RL loop that catches the
`KeyboardInterrupt` and goes on meets it: episodes reset (the last one's space freed) and
stepped, the timer handled by the SIGINT handler the process has once the env is built
(`robopursuit.interrupts.shield`, which every `Simulation` puts in), or by Python's own.
Interrupts that land outside a cycle (this script's own loop) are ignored, so that only
what happens inside pymunk's code is measured. Prints, on stderr, how many cycles ran and
how many were interrupted; a Chipmunk error aborts the process instead.
"""

from __future__ import annotations

import functools
import random
import signal
import sys
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

import pymunk

from robopursuit import interrupts


def in_cycle(frame: FrameType | None) -> bool:
    """Whether `frame` runs inside `cycle` or `env_cycle`."""
    while frame is not None:
        if frame.f_code.co_name in ("cycle", "env_cycle"):
            return True
        frame = frame.f_back
    return False


def make_space() -> pymunk.Space:
    """A space with 30 bodies and 30 static segments, as an arena has."""
    space = pymunk.Space()
    for _ in range(30):
        body = pymunk.Body(1.0, 1.0)
        space.add(body, pymunk.Circle(body, 0.5))
    space.add(*[pymunk.Segment(space.static_body, (0, k), (1, k), 0.1) for k in range(30)])
    return space


def cycle() -> None:
    """Build, step and free a space; raise an interrupt held back from pymunk."""
    space = make_space()
    space.step(0.01)
    del space
    interrupts.raise_if_lost()


def env_cycle(env: Any, seed: int) -> None:
    """A new episode of `env` (the last one's space is freed) and a few steps."""
    env.reset(seed=seed)
    for _ in range(5):
        env.step(env.action_space.sample())


def main() -> None:
    mode, cycles = sys.argv[1], int(sys.argv[2])
    if mode in ("library", "env-plain"):
        import gymnasium as gym

        import robopursuit.envs  # noqa: F401  (registers the envs)

        # gymnasium's passive checker is left out: an interrupted first reset trips it.
        env = gym.make("robopursuit/PursuerMotion-v0", disable_env_checker=True)
        env.action_space.seed(0)
        run: Callable[[int], None] = functools.partial(env_cycle, env)
        target = (signal.getsignal(signal.SIGINT) if mode == "library"
                  else signal.default_int_handler)
    else:
        interrupts.catch_lost_interrupts()

        def run(k: int) -> None:
            cycle()

        target = interrupts.on_interrupt if mode == "shield" else signal.default_int_handler
    assert callable(target)

    def handler(signum: int, frame: FrameType | None) -> None:
        if in_cycle(frame):
            target(signum, frame)

    run(0)  # compiles what a fresh checkout has not cached yet: not part of a cycle's time
    start = time.perf_counter()
    for k in range(100):
        run(k)
    per_cycle_s = (time.perf_counter() - start) / 100
    signal.signal(signal.SIGALRM, handler)
    rng = random.Random(0)
    interrupted = 0
    for k in range(cycles):
        signal.setitimer(signal.ITIMER_REAL, rng.uniform(1e-6, 1.5 * per_cycle_s))
        try:
            run(k)
        except KeyboardInterrupt:
            interrupted += 1
    signal.setitimer(signal.ITIMER_REAL, 0)
    print(f"cycles {cycles} interrupted {interrupted}", file=sys.stderr)


if __name__ == "__main__":
    main()
