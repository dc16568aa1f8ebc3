"""An experiment's learning curves (PNG, matplotlib)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from robopursuit.experiments.configs import ABLATION_ESTIMATORS
from robopursuit.experiments.job import slug
from robopursuit.files import write_atomic
from robopursuit.stats import mean_ci


def _curve(values: Sequence[Sequence[float]], block: int) -> tuple[np.ndarray, np.ndarray,
                                                                    np.ndarray]:
    """Block means per seed, then the mean and 95 % CI half-width over seeds."""
    n = min(len(v) for v in values)
    blocks = n // block
    per_seed = np.array([np.asarray(v[:blocks * block], float).reshape(blocks, block).mean(1)
                         for v in values])
    x = (np.arange(blocks) + 1) * block
    mean = per_seed.mean(0)
    half = np.array([mean_ci(per_seed[:, j]).half_width for j in range(blocks)])
    return x, mean, np.nan_to_num(half)


def plot_learning_curves(summary: Mapping[str, Any], results: Sequence[Mapping[str, Any]],
                         out: Path) -> list[Path]:
    """Learning curves (training-episode score, block means; mean and 95 % CI band over
    seeds), with the evaluation means of the baselines as horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    trained = {}
    for r in results:
        if r["train"]:
            trained.setdefault(r["name"], []).append(r)
    rows = summary["rows"]
    for name, runs in trained.items():
        scores = [[row["score"] for row in r["train"]] for r in runs]
        n = min(len(s) for s in scores)
        block = max(1, n // 40)
        x, mean, half = _curve(scores, block)
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(x, mean, label=f"{name} (training, ε-greedy)", color="C0")
        ax.fill_between(x, mean - half, mean + half, alpha=0.25, color="C0",
                        label="95 % CI over seeds")
        if summary["kind"] in ("phase1", "phase2"):
            baselines = sorted(((lab, r) for lab, r in rows.items() if lab != "learned"),
                               key=lambda kv: kv[1]["score_mean"])
            picks = [kv for kv in baselines if kv[0] in ("directional", "greedy")]
            best_fixed = [kv for kv in baselines if kv[0].startswith("behavior:")
                          and kv[0] != "behavior:uniform"]
            if best_fixed:
                best = (min if summary["kind"] == "phase2" else max)(
                    best_fixed, key=lambda kv: kv[1]["score_mean"])
                picks.append(best)
            for k, (lab, r) in enumerate(picks):
                ax.axhline(r["score_mean"], ls="--", color=f"C{k + 1}",
                           label=f"{lab} (evaluation)")
            if "learned" in rows:
                ax.axhline(rows["learned"]["score_mean"], ls=":", color="C0",
                           label="learned (evaluation, ε = 0)")
        ax.set_xlabel("training episode")
        ax.set_ylabel("score (evader's)")
        ax.set_title(f"{summary['kind']} on {Path(summary['world']).stem}: {name}, "
                     f"{len(runs)} seeds, block mean of {block}")
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        path = out / f"learning_curve_{slug(name)}.png"
        write_atomic(path, partial(fig.savefig, dpi=120))
        plt.close(fig)
        written.append(path)
        probe_runs = [r for r in runs if r["probes"]]
        if probe_runs:
            fig, ax = plt.subplots(figsize=(7, 4))
            for k, role in enumerate(("pursuer", "evader")):
                series = [[p["score"] for p in r["probes"] if p["role"] == role]
                          for r in probe_runs]
                if not series or not series[0]:
                    continue
                xs = [p["episode"] for p in probe_runs[0]["probes"] if p["role"] == role]
                _, m, h = _curve(series, 1)
                opp = "vs greedy evader" if role == "pursuer" else "vs directional pursuers"
                ax.plot(xs[:len(m)], m, marker="o", color=f"C{k}",
                        label=f"co-learning {role}s {opp}")
                ax.fill_between(xs[:len(m)], m - h, m + h, alpha=0.2, color=f"C{k}")
            ax.set_xlabel("training episode")
            ax.set_ylabel("evaluation score (evader's), ε = 0")
            ax.set_title(f"phase3 probes: each side against a fixed opponent, "
                         f"{len(probe_runs)} seeds")
            ax.legend(fontsize=7)
            fig.tight_layout()
            path = out / f"probes_{slug(name)}.png"
            write_atomic(path, partial(fig.savefig, dpi=120))
            plt.close(fig)
            written.append(path)
    if summary["kind"] == "ablation" and trained:
        written.append(_plot_ablation(summary, trained, out, plt))
    return written


def _plot_ablation(summary: Mapping[str, Any], trained: Mapping[str, Sequence[Mapping]],
                   out: Path, plt: Any) -> Path:
    """All the ablation's learners in one figure: a panel per noise level, a line per
    estimator (mean over seeds of block means; the per-row PNGs carry the CI bands)."""
    noises = sorted({name.rsplit("×", 1)[1] for name in trained}, key=float)
    fig, axes = plt.subplots(1, len(noises), figsize=(6 * len(noises), 4), sharey=True,
                             squeeze=False)
    for ax, noise in zip(axes[0], noises, strict=True):
        for k, estimator in enumerate(ABLATION_ESTIMATORS):
            runs = trained.get(f"{estimator} ×{noise}") or trained.get(f"{estimator} ×1")
            if not runs:
                continue
            scores = [[row["score"] for row in r["train"]] for r in runs]
            block = max(1, min(len(v) for v in scores) // 20)
            x, mean, _ = _curve(scores, block)
            ax.plot(x, mean, color=f"C{k}", label=estimator if estimator != "truth" or
                    noise == "1" else "truth (×1)")
        ax.set_title(f"sensor noise ×{noise}")
        ax.set_xlabel("training episode")
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("training score (evader's), mean over seeds")
    fig.suptitle(f"ablation on {Path(summary['world']).stem}: learned pursuers by estimator")
    fig.tight_layout()
    path = out / "learning_curves_ablation.png"
    write_atomic(path, partial(fig.savefig, dpi=120))
    plt.close(fig)
    return path
