"""Do worlds of a tiled batch play the game `Simulation` plays? Two-sample tests.

    python tools/batch_agreement.py                      # classic, ukf, B = 64, 512 + 512
    python tools/batch_agreement.py --worlds 256 --estimator truth

A world at a tile offset rounds its coordinates differently from a single world, so its
episodes drift apart from `Simulation`'s of the same seed after a while (the first 100
steps agree to 1e-9 m: tests/test_batch_core.py). What must hold is that they are the
same game: the same capture rate and the same score distribution. This tool plays
`--episodes` episodes with `Simulation` (seeds from 0) and as many in a batch of
`--worlds` worlds (seeds from 1,000,000, each world playing `--episodes` / B of them, all
started episodes finished so short episodes are not favoured), both with the world's own
controllers, and prints Fisher's exact test on the capture counts and the two-sample
Kolmogorov–Smirnov and Mann–Whitney tests on the scores.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
from scipy import stats

from robopursuit import Simulation, load_world
from robopursuit.batch import BatchSimulation

BATCH_SEED_BASE = 1_000_000


def single_episodes(world: str, estimator: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(captured (n,) bool, score (n,)) of `Simulation` episodes with seeds 0..n-1."""
    sim = Simulation(load_world(world), estimator=estimator)
    captured, score = [], []
    for seed in range(n):
        result = sim.run_episode(seed)
        captured.append(result.captured)
        score.append(result.score)
    return np.array(captured), np.array(score)


def batch_episodes(world: str, estimator: str, b: int, per_world: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(captured, score) of B × `per_world` batch episodes: world k plays the seeds
    BATCH_SEED_BASE + k, + k + B, ..., every one to its end."""
    sim = BatchSimulation(world, b, seeds=BATCH_SEED_BASE + np.arange(b),
                          estimator=estimator)
    played = np.zeros(b, dtype=np.int64)
    captured, score = [], []
    while (played < per_world).any():
        active = played < per_world
        rec = sim.step(active=active) if not active.all() else sim.step()
        done = rec.done & active
        if done.any():
            for k in np.flatnonzero(done).tolist():
                captured.append(rec.outcome[k] == 1)
                score.append(float(rec.score[k]))
            played[done] += 1
            again = done & (played < per_world)
            if again.any():
                sim.reset(worlds=again)
            # Worlds with all their episodes played stay finished: reset them to hold.
            finished = done & (played >= per_world)
            if finished.any():
                sim.reset(worlds=finished)
    sim.close()
    return np.array(captured), np.array(score)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--world", default="classic")
    parser.add_argument("--estimator", default="ukf")
    parser.add_argument("--worlds", type=int, default=64, help="B of the batch")
    parser.add_argument("--episodes", type=int, default=512)
    args = parser.parse_args(argv)
    per_world = math.ceil(args.episodes / args.worlds)
    n = per_world * args.worlds
    t0 = time.perf_counter()
    cap_s, score_s = single_episodes(args.world, args.estimator, n)
    t1 = time.perf_counter()
    cap_b, score_b = batch_episodes(args.world, args.estimator, args.worlds, per_world)
    t2 = time.perf_counter()
    table = [[int(cap_s.sum()), int((~cap_s).sum())], [int(cap_b.sum()), int((~cap_b).sum())]]
    fisher = stats.fisher_exact(table)
    ks = stats.ks_2samp(score_s, score_b)
    mw = stats.mannwhitneyu(score_s, score_b)
    print(f"{args.world}, {args.estimator}, the world's own controllers; {n} episodes each "
          f"(Simulation seeds 0..{n - 1}: {t1 - t0:.0f} s; batch of B = {args.worlds}, seeds "
          f"from {BATCH_SEED_BASE:,}: {t2 - t1:.0f} s)\n")
    print("| | Simulation | batch |")
    print("|--|--:|--:|")
    print(f"| episodes | {n} | {len(cap_b)} |")
    print(f"| capture rate | {cap_s.mean():.3f} | {cap_b.mean():.3f} |")
    print(f"| mean score | {score_s.mean():.1f} | {score_b.mean():.1f} |")
    print(f"| median score | {np.median(score_s):.1f} | {np.median(score_b):.1f} |")
    print(f"| score std | {score_s.std(ddof=1):.1f} | {score_b.std(ddof=1):.1f} |")
    print(f"\nFisher's exact test, capture counts: p = {fisher.pvalue:.3f}")
    print(f"Kolmogorov-Smirnov, scores: D = {ks.statistic:.3f}, p = {ks.pvalue:.3f}")
    print(f"Mann-Whitney U, scores: U = {mw.statistic:.0f}, p = {mw.pvalue:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
