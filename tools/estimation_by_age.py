"""Where an estimator's position error comes from: `robopursuit estimate`'s samples split by
how long ago the observer last measured the target, and by the target's role.

    python tools/estimation_by_age.py [--world classic] [--episodes 10] [--seed S]
                                      [--estimator particle --estimator ukf --estimator raw]

Plays the same baseline episodes `robopursuit estimate WORLD --episodes N` plays (the
world's own controllers, its default seed) and replays each estimator on them. A sample is
what `estimate` counts: a (step, observer, target) after the observer's first measurement
of the target. Its *age* is the time since the observer last measured the target (0 at a
step with a measurement). Per age bracket it prints the share of the samples, each
estimator's RMSE of the mean there, the first estimator's √(mean trace Σ) (how wide its
belief says it is) and the share of the first estimator's squared error the bracket
holds; then the same shares by the target's role.
"""

from __future__ import annotations

import argparse

import numpy as np

from robopursuit.estimator_quality import record_episodes, replay
from robopursuit.world import load_world

#: Age brackets (s): measured now, then (low, high].
BRACKETS = ((0.0, 0.0), (0.0, 1.0), (1.0, 3.0), (3.0, 10.0), (10.0, np.inf))


def ages_s(seen: np.ndarray, dt_s: float) -> np.ndarray:
    """(K+1, N, N) time since each pair was last measured (inf before the first time)."""
    age = np.empty(seen.shape)
    last = np.full(seen.shape[1:], -np.inf)
    for k in range(seen.shape[0]):
        last = np.where(seen[k], k, last)
        age[k] = (k - last) * dt_s
    return age


def bracket_name(low: float, high: float) -> str:
    """A bracket as the table labels it."""
    if high == 0.0:
        return "measured now"
    if not np.isfinite(high):
        return f"over {low:g} s"
    return f"up to {high:g} s" if low == 0.0 else f"{low:g}–{high:g} s"


def root_mean(values: np.ndarray) -> str:
    """√mean of `values` to two decimals, n/a for none."""
    return f"{np.sqrt(values.mean()):.2f}" if values.size else "n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", default="classic")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--estimator", action="append", default=None)
    args = ap.parse_args()
    names = args.estimator or ["particle", "ukf", "raw"]
    world = load_world(args.world)
    traces = record_episodes(world, args.episodes, seed=args.seed)
    off = ~np.eye(world.n_robots, dtype=bool)
    role = np.array([r.role for r in world.robots])
    age, sq, spread, target_role = [], {n: [] for n in names}, [], []
    for tr in traces:
        seen = tr.seen
        ever = np.logical_or.accumulate(seen, axis=0) & off
        age.append(ages_s(seen, tr.dt_s)[ever])
        target_role.append(np.broadcast_to(role[None, None, :], ever.shape)[ever])
        for n in names:
            rep = replay(world, n, tr)
            e = rep.mean_m - tr.positions_m[:, None, :, :]
            sq[n].append((e * e).sum(-1)[ever])
            if n == names[0]:
                spread.append(np.trace(rep.cov_m2, axis1=-2, axis2=-1)[ever])
    a = np.concatenate(age)
    err = {n: np.concatenate(v) for n, v in sq.items()}
    tr_cov = np.concatenate(spread)
    roles = np.concatenate(target_role)
    first = names[0]
    total = err[first].sum()
    print(f"{args.world}, {args.episodes} episodes, {a.size} samples; overall RMSE: "
          + ", ".join(f"{n} {np.sqrt(err[n].mean()):.3f} m" for n in names))
    print("| since last measured | share of samples | "
          + " | ".join(f"{n} RMSE m" for n in names)
          + f" | {first} √(mean tr Σ) m | share of {first}'s squared error |")
    print("|---" * (4 + len(names)) + "|")
    for low, high in BRACKETS:
        m = (a == 0.0) if high == 0.0 else (a > low) & (a <= high)
        cells = [root_mean(err[n][m]) for n in names] + [root_mean(tr_cov[m])]
        print(f"| {bracket_name(low, high)} | {100 * m.mean():.1f} % | " + " | ".join(cells)
              + f" | {100 * err[first][m].sum() / total:.1f} % |")
    for r in ("pursuer", "evader"):
        m = roles == r
        print(f"target {r}: {100 * m.mean():.1f} % of the samples, "
              f"{100 * err[first][m].sum() / total:.1f} % of {first}'s squared error")


if __name__ == "__main__":
    main()
