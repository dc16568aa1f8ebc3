"""Bit-for-bit check of a change: a digest of every step of many setups.

    python tools/step_hash.py --out before.txt          # on the code before the change
    python tools/step_hash.py --compare before.txt      # after it: exit 1 on any difference
    python tools/step_hash.py --quick                   # classic and open, two seeds

A setup is a world × controllers (the world's own; learning pursuers; a learning evader)
× estimator (truth, ukf, particle, polar, and grid on `classic`). Each plays `--seeds`
episodes with one `Simulation`, so the learners' θ carries from episode to episode as in
training, and hashes at every step the true state, the commands, the measurements, every
belief (particles and cell masses included), the ages, the rewards and the decisions (Q
values, TD error, ε), then each learner's θ. A speed-up claimed to change nothing shows
the same digest on every line; a change that moves one setup shows which.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from robopursuit import Simulation, load_world

ESTIMATORS = ("truth", "ukf", "particle", "polar", "grid")
#: Controllers by setup name (world overrides).
CONTROLLERS = {"own": {}, "learning-pursuers": {"pursuers": {"controller": "learning"}},
               "learning-evader": {"evader": {"controller": "learning"}}}
GRID_WORLDS = ("classic",)  # the grid filter is slow: one world is enough to cover it


def _feed(h: hashlib._Hash, value: object) -> None:
    """Hash an array by dtype, shape and bytes (None as a marker)."""
    if value is None:
        h.update(b"-")
        return
    a = np.ascontiguousarray(value)
    h.update(f"{a.dtype}{a.shape}".encode())
    h.update(a.tobytes())


def setup_digest(world_name: str, controllers: str, estimator: str,
                 seeds: tuple[int, ...]) -> tuple[int, str]:
    """(steps played, SHA-256 of every step) of one setup."""
    over = CONTROLLERS[controllers]
    world = load_world(world_name)
    sim = Simulation(world.with_overrides(**over) if over else world, estimator=estimator)
    h = hashlib.sha256()
    steps = 0
    for seed in seeds:
        rec = sim.reset(seed)
        while not rec.done:
            rec = sim.step()
            steps += 1
            b, m = rec.beliefs, rec.measurements
            for a in (rec.positions_m, rec.velocities_mps, rec.desired_velocity_mps, rec.moves,
                      rec.rewards, m.range_m, m.bearing_rad, m.status, b.mean_m, b.cov_m2,
                      b.velocity_mps, b.points_m, b.particles_m, b.particle_weights,
                      b.cell_mass, b.age_s):
                _feed(h, a)
            for d in rec.decisions:
                if d is not None:  # Decision.q is a dict: hash its items, never its address
                    q = None if d.q is None else sorted(d.q.items())
                    h.update(repr((d.behavior, q, d.td_error, d.epsilon)).encode())
        for c in sim.controllers:
            learner = getattr(c, "learner", None)
            if learner is not None:
                _feed(h, learner.theta)
    return steps, h.hexdigest()[:16]


def setups(worlds: tuple[str, ...], estimators: tuple[str, ...]
           ) -> Iterator[tuple[str, str, str]]:
    """(world, controllers, estimator) in a fixed order."""
    for w in worlds:
        for c in CONTROLLERS:
            for e in estimators:
                if e != "grid" or w in GRID_WORLDS:
                    yield w, c, e


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--worlds", default="classic,open,warren,small",
                        help="comma-separated bundled worlds")
    parser.add_argument("--estimators", default=",".join(ESTIMATORS))
    parser.add_argument("--seeds", default="7,8,9", help="comma-separated episode seeds")
    parser.add_argument("--quick", action="store_true",
                        help="classic and open, seeds 7 and 8")
    parser.add_argument("--out", type=Path, help="also write the lines to this file")
    parser.add_argument("--compare", type=Path,
                        help="a file an earlier run wrote: print what differs, exit 1 if any")
    args = parser.parse_args()
    worlds = ("classic", "open") if args.quick else tuple(args.worlds.split(","))
    seeds = (7, 8) if args.quick else tuple(int(s) for s in args.seeds.split(","))
    lines = []
    for w, c, e in setups(worlds, tuple(args.estimators.split(","))):
        steps, digest = setup_digest(w, c, e, seeds)
        line = f"{w:8s} {c:18s} {e:9s} steps {steps:5d} {digest}"
        lines.append(line)
        print(line, flush=True)
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    if args.compare:
        before = args.compare.read_text().splitlines()
        differ = [(a, b) for a, b in zip(before, lines, strict=False) if a != b]
        if differ or len(before) != len(lines):
            for a, b in differ:
                print(f"differs: {a}\n    now: {b}", file=sys.stderr)
            if len(before) != len(lines):
                print(f"{len(before)} setups before, {len(lines)} now", file=sys.stderr)
            return 1
        print(f"all {len(lines)} setups the same as {args.compare}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
