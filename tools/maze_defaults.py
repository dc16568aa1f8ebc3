"""Capture rate and score of the default robots with each estimator on generated mazes:
the measurement the generated worlds' defaults are chosen from (docs/drafts/mazes.md).

Usage: python tools/maze_defaults.py [--mazes NAME ...] [--estimators E ...]
       [--episodes 20] [--out runs/maze_defaults.jsonl] [--set TABLE.KEY=VALUE ...]

Each (maze, estimator) plays the world's default controllers (as `robopursuit run WORLD
--estimator E --episodes N` does: episode seeds world seed + k) and appends one JSON line
``{"maze", "estimator", "episodes", "capture_rate", "score_mean", "score_ci95",
"steps_mean", "wall_s"}`` to --out; pairs already in --out are skipped (the run resumes).
Then it prints a Markdown table, mazes by estimators, of capture rate and mean score.
One process, one core: the machine it was written on is shared.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from robopursuit import Simulation, load_world
from robopursuit.stats import mean_ci

#: The mazes the defaults are chosen on: ten sizes from 12x7 to 32x32, two seeds each.
SIZES = ("12x7", "16x9", "20x11", "24x13", "28x15", "20x20", "24x24", "32x17", "28x27",
         "32x32")
CHOSEN = tuple(f"generated:{s}:{seed}" for s in SIZES for seed in (1, 2))
#: Held out: the same sizes, other seeds (and asymmetric ones), never looked at to choose.
HELD_OUT = tuple(f"generated:{s}:{seed}" for s in SIZES for seed in (101,)) + tuple(
    f"generated:{s}:{seed}:symmetric=false" for s in SIZES for seed in (201,))
ESTIMATORS = ("truth", "raw", "polar", "ukf", "grid", "particle")


def measure(maze: str, estimator: str, episodes: int,
            overrides: dict[str, dict[str, object]]) -> dict[str, object]:
    """One (maze, estimator) row: `episodes` episodes of the world's default robots."""
    world = load_world(maze)
    tables = {t: dict(v) for t, v in overrides.items()}
    tables.setdefault("estimation", {})["method"] = estimator
    world = world.with_overrides(source="--set", **tables)
    sim = Simulation(world, seed=world.seed)
    start = time.perf_counter()
    results = [sim.run_episode(seed=world.seed + k) for k in range(episodes)]
    score = mean_ci([r.score for r in results])
    return {"maze": maze, "estimator": estimator, "episodes": episodes,
            "overrides": overrides,
            "capture_rate": sum(r.captured for r in results) / episodes,
            "score_mean": score.mean, "score_ci95": score.half_width,
            "steps_mean": sum(r.steps for r in results) / episodes,
            "wall_s": round(time.perf_counter() - start, 2)}


def table(rows: list[dict[str, object]], mazes: list[str], estimators: list[str]) -> str:
    """Markdown: one row per maze, capture rate / mean score per estimator, then the
    mean over mazes and the number of mazes with capture >= 95 %."""
    got = {(r["maze"], r["estimator"]): r for r in rows}
    head = "| maze | " + " | ".join(estimators) + " |"
    lines = [head, "|---" * (len(estimators) + 1) + "|"]
    for m in mazes:
        cells = [(f"{got[m, e]['capture_rate']:.2f} / {got[m, e]['score_mean']:+.0f}"
                  if (m, e) in got else "") for e in estimators]
        lines.append(f"| `{m}` | " + " | ".join(cells) + " |")
    for what in ("mean", "mazes >= 0.95"):
        cells = []
        for e in estimators:
            rs = [got[m, e] for m in mazes if (m, e) in got]
            if not rs:
                cells.append("")
            elif what == "mean":
                cap = sum(float(r["capture_rate"]) for r in rs) / len(rs)
                sc = sum(float(r["score_mean"]) for r in rs) / len(rs)
                cells.append(f"{cap:.2f} / {sc:+.0f}")
            else:
                cells.append(f"{sum(float(r['capture_rate']) >= 0.95 for r in rs)} of {len(rs)}")
        lines.append(f"| {what} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mazes", nargs="+", default=list(CHOSEN),
                   help="world names (default: the 20 chosen mazes; 'held-out' for the others)")
    p.add_argument("--estimators", nargs="+", default=list(ESTIMATORS))
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--out", default="runs/maze_defaults.jsonl")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="TABLE.KEY=VALUE", help="a world override for every row")
    args = p.parse_args()
    mazes = list(HELD_OUT) if args.mazes == ["held-out"] else args.mazes
    overrides: dict[str, dict[str, object]] = {}
    for item in args.overrides:
        key, _, text = item.partition("=")
        table_name, _, name = key.rpartition(".")
        try:
            value: object = json.loads(text)
        except ValueError:
            value = text
        overrides.setdefault(table_name, {})[name] = value
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = [json.loads(line) for line in out.read_text().splitlines()] if out.exists() else []
    rows = [r for r in rows if r.get("overrides", {}) == overrides
            and r["episodes"] == args.episodes]
    done = {(r["maze"], r["estimator"]) for r in rows}
    for maze in mazes:
        for est in args.estimators:
            if (maze, est) in done:
                continue
            row = measure(maze, est, args.episodes, overrides)
            rows.append(row)
            with out.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(f"{maze:<36s} {est:<9s} capture {row['capture_rate']:.2f} score "
                  f"{row['score_mean']:+8.1f} ({row['wall_s']} s)", flush=True)
    print(table(rows, mazes, args.estimators))


if __name__ == "__main__":
    main()
