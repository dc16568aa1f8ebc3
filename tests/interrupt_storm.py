"""A storm of interrupts against pymunk: spaces built, stepped and freed while a one-shot
timer (SIGALRM, at a random moment of each cycle) interrupts them.

    python tests/interrupt_storm.py shield|plain CYCLES

``shield``: the timer is handled by the command line's SIGINT handler
(`robopursuit.interrupts.on_interrupt`), ``plain`` by Python's own. Interrupts that land
outside `cycle` (this script's own loop) are ignored, so that only what happens inside
pymunk's code is measured. Prints, on stderr, how many cycles ran and how many were
interrupted; a Chipmunk error aborts the process instead.
"""

from __future__ import annotations

import random
import signal
import sys
import time
from types import FrameType

import pymunk

from robopursuit import interrupts


def in_cycle(frame: FrameType | None) -> bool:
    """Whether `frame` runs inside `cycle`."""
    while frame is not None:
        if frame.f_code.co_name == "cycle":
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


def main() -> None:
    mode, cycles = sys.argv[1], int(sys.argv[2])
    interrupts.catch_lost_interrupts()
    target = interrupts.on_interrupt if mode == "shield" else signal.default_int_handler

    def handler(signum: int, frame: FrameType | None) -> None:
        if in_cycle(frame):
            target(signum, frame)

    start = time.perf_counter()
    for _ in range(100):
        cycle()
    per_cycle_s = (time.perf_counter() - start) / 100
    signal.signal(signal.SIGALRM, handler)
    rng = random.Random(0)
    interrupted = 0
    for _ in range(cycles):
        signal.setitimer(signal.ITIMER_REAL, rng.uniform(1e-6, 1.5 * per_cycle_s))
        try:
            cycle()
        except KeyboardInterrupt:
            interrupted += 1
    signal.setitimer(signal.ITIMER_REAL, 0)
    print(f"cycles {cycles} interrupted {interrupted}", file=sys.stderr)


if __name__ == "__main__":
    main()
