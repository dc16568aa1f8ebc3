"""A storm of Ctrl-C against a gymnasium env, as an RL loop stopped and restarted meets it:
episodes reset and stepped while a one-shot timer (SIGALRM, at a random moment of each
cycle) interrupts them, and the loop catches the `KeyboardInterrupt` and goes on.

    python tests/env_interrupt_storm.py library|plain CYCLES

``library``: the timer is handled by whatever SIGINT handler the process has once the env
is built (`robopursuit.interrupts.shield`, put in by every `Simulation`); ``plain``: by
Python's own. Prints, on stderr, how many cycles ran and how many were interrupted; a
Chipmunk error aborts the process instead (with Python's own handler 2 of 4 storms of
1,500 cycles did).
"""

from __future__ import annotations

import random
import signal
import sys
import time
from types import FrameType

import gymnasium as gym

import robopursuit.envs  # noqa: F401  (registers the envs)


def in_cycle(frame: FrameType | None) -> bool:
    """Whether `frame` runs inside `cycle` (interrupts elsewhere are not measured)."""
    while frame is not None:
        if frame.f_code.co_name == "cycle":
            return True
        frame = frame.f_back
    return False


def cycle(env: gym.Env, seed: int) -> None:
    """A new episode (the last one's pymunk space is freed) and a few steps."""
    env.reset(seed=seed)
    for _ in range(5):
        env.step(env.action_space.sample())


def main() -> None:
    mode, cycles = sys.argv[1], int(sys.argv[2])
    # gymnasium's passive checker is left out: an interrupted first reset trips it.
    env = gym.make("robopursuit/PursuerMotion-v0", disable_env_checker=True)
    env.action_space.seed(0)
    target = signal.getsignal(signal.SIGINT) if mode == "library" else signal.default_int_handler
    assert callable(target)

    def handler(signum: int, frame: FrameType | None) -> None:
        if in_cycle(frame):
            target(signum, frame)

    start = time.perf_counter()
    for k in range(20):
        cycle(env, k)
    per_cycle_s = (time.perf_counter() - start) / 20
    signal.signal(signal.SIGALRM, handler)
    rng = random.Random(0)
    interrupted = 0
    for k in range(cycles):
        signal.setitimer(signal.ITIMER_REAL, rng.uniform(1e-6, 1.5 * per_cycle_s))
        try:
            cycle(env, k)
        except KeyboardInterrupt:
            interrupted += 1
    signal.setitimer(signal.ITIMER_REAL, 0)
    print(f"cycles {cycles} interrupted {interrupted}", file=sys.stderr)


if __name__ == "__main__":
    main()
