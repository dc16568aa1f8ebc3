"""An experiment's results: the summary over seeds and episodes, Welch's tests, and the
Markdown table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robopursuit.experiments.configs import ABLATION_ESTIMATORS, ABLATION_NOISE
from robopursuit.experiments.episodes import summarize_episodes
from robopursuit.stats import format_mean_ci, mean_ci, paired_test, strict_json, welch_test


def summarize_experiment(kind: str, world: str, results: Sequence[Mapping[str, Any]],
                         configs: Sequence[Mapping[str, Any]], wall_s: float,
                         workers: int | None, command: str = "") -> dict[str, Any]:
    """Per evaluated pairing: score mean ± 95 % CI over seeds (each seed's mean over its
    evaluation episodes is one sample) and over all episodes, capture rate, time to
    capture; Welch's t of the learned pairing against each other one, and the paired
    difference over the seeds both played on the same held-out episodes."""
    by_label: dict[str, dict[int, list[dict[str, Any]]]] = {}
    train_wall: dict[str, list[float]] = {}
    for r in results:
        for label, eps in r["eval"].items():
            by_label.setdefault(label, {})[r["seed"]] = eps
        if r["train"]:
            train_wall.setdefault(r["name"], []).append(r["wall_s"])
    rows = {}
    for label, per_seed in by_label.items():
        per_seed = dict(sorted(per_seed.items()))
        seed_means = [float(np.mean([e["score"] for e in eps])) for eps in per_seed.values()]
        all_eps = [e for eps in per_seed.values() for e in eps]
        over_seeds = mean_ci(seed_means)
        over_eps = summarize_episodes(all_eps)
        captured = [e["time_s"] for e in all_eps if e["captured"]]
        rows[label] = {
            "seeds": len(per_seed), "episodes": len(all_eps),
            "score_mean": over_seeds.mean, "score_ci95_seeds": over_seeds.half_width,
            "score_ci95_episodes": over_eps["score_ci95"],
            "capture_rate": over_eps["capture_rate"],
            "time_to_capture_s": float(np.mean(captured)) if captured else None,
            "seed_list": list(per_seed), "seed_means": seed_means,
            "seed_episodes": [[e["seed"] for e in eps] for eps in per_seed.values()],
            "scores": [e["score"] for e in all_eps]}
    learned = [lab for lab in rows if lab in ("learned", "learned vs learned")
               or lab.split(" ×")[0] in ABLATION_ESTIMATORS]
    tests = {}
    for lab in learned:
        others = [o for o in rows if o != lab]
        if kind == "ablation":  # against the truth-fed learners and its own directional row
            est, noise = lab.split(" ×")
            others = [o for o in (_truth_label(rows, noise), f"directional {est} ×{noise}")
                      if o in rows and o != lab]
        for other in others:
            row = rows[other]
            a, b = rows[lab], row
            tests.setdefault(lab, {})[other] = {
                "p_episodes": _welch(a["scores"], b["scores"]),
                "p_seeds": _welch(a["seed_means"], b["seed_means"]),
                "ci_apart": _ci_apart(a, b), **_paired(a, b)}
    # strict JSON: a CI of one seed is null, not NaN
    return strict_json({"kind": kind, "world": world, "command": command, "wall_s": wall_s,
                        "workers": workers, "training_wall_s": dict(train_wall),
                        "rows": rows, "welch": tests,
                        "configs": [{k: v for k, v in c.items() if k != "out"}
                                    for c in configs]})


def _welch(a: Sequence[float], b: Sequence[float]) -> float | None:
    if len(a) < 2 or len(b) < 2:
        return None
    if np.std(a) == 0 and np.std(b) == 0:
        return 0.0 if np.mean(a) != np.mean(b) else 1.0
    return welch_test(a, b)


def _paired(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """Paired over seeds: the mean of (a's seed mean − b's) over the seeds both rows
    evaluated on the same episodes, its 95 % CI and the paired t-test's p (None where
    fewer than two seeds pair)."""
    def by_seed(row: Mapping[str, Any]) -> dict[int, tuple[float, list[int]]]:
        return {s: (m, eps) for s, m, eps in zip(row["seed_list"], row["seed_means"],
                                                 row["seed_episodes"], strict=True)}

    sa, sb = by_seed(a), by_seed(b)
    common = [s for s in sa if s in sb and sa[s][1] == sb[s][1]]
    if len(common) < 2:
        return {"paired_seeds": len(common), "paired_difference": None,
                "paired_ci95": None, "p_paired": None}
    diff, p = paired_test([sa[s][0] for s in common], [sb[s][0] for s in common])
    return {"paired_seeds": len(common), "paired_difference": diff.mean,
            "paired_ci95": diff.half_width, "p_paired": p}


def _ci_apart(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    ha, hb = a["score_ci95_seeds"], b["score_ci95_seeds"]
    if ha is None or hb is None or math.isnan(ha) or math.isnan(hb):
        return False
    return (a["score_mean"] + ha < b["score_mean"] - hb
            or b["score_mean"] + hb < a["score_mean"] - ha)


def _truth_label(rows: Mapping[str, Any], noise: str) -> str:
    """The truth-fed learners' row for a noise level (true beliefs ignore the noise)."""
    label = f"truth ×{noise}"
    return label if label in rows else "truth ×1"


def _ablation_markdown(summary: Mapping[str, Any]) -> list[str]:
    """Estimator × noise table: learned and directional scores, learned vs truth."""
    rows = summary["rows"]
    lines = ["", "| estimator | " + " | ".join(
        f"learned ×{n:g} | directional ×{n:g} | learned vs truth ×{n:g}"
        for n in ABLATION_NOISE) + " |", "|---" * (1 + 3 * len(ABLATION_NOISE)) + "|"]
    for est in ABLATION_ESTIMATORS:
        cells = [f"`{est}`"]
        for n in ABLATION_NOISE:
            learned = rows.get(f"{est} ×{n:g}")
            base = rows.get(f"directional {est} ×{n:g}")
            truth_label = _truth_label(rows, f"{n:g}")
            truth = rows.get(truth_label)
            if est == "truth":
                learned, base = rows.get("truth ×1"), rows.get("directional truth ×1")
            cells.append("–" if learned is None else
                         format_mean_ci(learned["score_mean"], learned["score_ci95_seeds"]))
            cells.append("–" if base is None else
                         format_mean_ci(base["score_mean"], base["score_ci95_seeds"]))
            if learned is None or truth is None or truth["score_mean"] == 0:
                cells.append("–")
            else:
                rel = (learned["score_mean"] - truth["score_mean"]) / abs(truth["score_mean"])
                p = summary["welch"].get(f"{est} ×{n:g}", {}).get(truth_label, {})
                cells.append(f"{100 * rel:+.0f} %" + (f" (p = {_fmtp(p['p_episodes'])})"
                                                       if p else ""))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "“learned vs truth”: (score − truth-fed learners' score) / |truth-fed "
              "score| at the same noise; positive = worse for the pursuers; p: Welch over "
              "episodes."]
    return lines


def results_markdown(summary: Mapping[str, Any]) -> str:
    """The results table (and the Welch tests) as Markdown."""
    rows = summary["rows"]
    lines = [f"### {summary['kind']} on `{Path(summary['world']).stem}`", ""]
    if summary.get("command"):
        lines += ["```", summary["command"], "```", ""]
    any_row = next(iter(rows.values()))
    lines += [f"Score: mean ± 95 % CI over {any_row['seeds']} seeds (each seed's mean over "
              f"its evaluation episodes is one sample); in brackets the 95 % CI over all "
              f"{any_row['episodes']} episodes. Evaluation with ε = 0 on held-out seeds. "
              "Scores are the evader's: lower is better for the pursuers.", "",
              "| controller | score | (CI over episodes) | capture rate | time to capture (s) |",
              "|---|---|---|---|---|"]
    for label, r in sorted(rows.items(), key=lambda kv: kv[1]["score_mean"]):
        ttc = "–" if r["time_to_capture_s"] is None else f"{r['time_to_capture_s']:.1f}"
        ci_eps = _fmt(r["score_ci95_episodes"])
        lines.append(f"| {label} | {format_mean_ci(r['score_mean'], r['score_ci95_seeds'])} | "
                     f"{'–' if ci_eps is None else '± ' + ci_eps} | {r['capture_rate']:.2f} | "
                     f"{ttc} |")
    if summary["kind"] == "ablation":
        lines += _ablation_markdown(summary)
    for lab, tests in summary["welch"].items():
        lines += ["", f"Welch's t-test, **{lab}** against each (p over episodes / over seed "
                  "means; CIs apart = the 95 % CIs over seeds do not overlap); paired: "
                  f"**{lab}** minus the other, seed by seed on the same held-out episodes "
                  "(mean ± 95 % CI over seeds; negative = better for the pursuers) and the "
                  "paired t-test's p:", "",
                  "| against | p (episodes) | p (seeds) | CIs apart | paired difference | "
                  "p (paired) |", "|---|---|---|---|---|---|"]
        for other, t in tests.items():
            diff = ("–" if t.get("paired_difference") is None else
                    f"{t['paired_difference']:+.1f}"
                    + ("" if t["paired_ci95"] is None else f" ± {t['paired_ci95']:.1f}"))
            lines.append(f"| {other} | {_fmtp(t['p_episodes'])} | {_fmtp(t['p_seeds'])} | "
                         f"{'yes' if t['ci_apart'] else 'no'} | {diff} | "
                         f"{_fmtp(t.get('p_paired'))} |")
    if summary.get("training_wall_s"):
        lines += ["", "Training wall time per job (s): " + ", ".join(
            f"{k}: {np.mean(v):.0f} (max {max(v):.0f})"
            for k, v in summary["training_wall_s"].items())]
    where = ("on Ray" if summary["workers"] is None else
             f"with {summary['workers']} worker(s)")
    lines += ["", f"Whole experiment: {summary['wall_s']:.0f} s {where}."]
    return "\n".join(lines) + "\n"


def _fmt(x: float | None) -> str | None:
    """`x` to one decimal; None when there is no value (a CI of one sample)."""
    return None if x is None or not math.isfinite(x) else f"{x:.1f}"


def _fmtp(p: float | None) -> str:
    return "–" if p is None else (f"{p:.2g}" if p >= 1e-4 else "<1e-4")
