"""Benchmark: µs per track update (predict + update) of the UKF implementations.

Runs the per-track filterpy reference (`FilterpyUKFBank`) and the batched implementation
(`BatchedUKF`, NumPy and — when installed — numba) on the same synthetic tracks: targets
2–8 m from their observers moving at constant velocity with white acceleration, measured
in range and bearing every step with a 5 % dropout. Prints one table; the ratio is
filterpy's time over the batched one's. Also prints the full `ukf` estimator step (predict,
update, beliefs) for a 5-robot world (20 pairs), which is what the control loop pays.

    python tools/bench_estimation.py [--repeats 5]
    python tools/bench_estimation.py --replay classic [--estimator particle] [--episodes 3]

`--replay WORLD` instead times each estimator's step on recorded baseline episodes of a
world (what `robopursuit estimate` replays): µs of CPU time per control step of `predict`,
of `update` and of `beliefs()` with its `point_m`, the best of `--repeats` passes. CPU time
(of this process) moves less with other processes' load than wall time does.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from robopursuit.estimation.ukf import BatchedUKF, FilterpyUKFBank, UKFParams
from robopursuit.geometry import wrap_angle

DT_S = 0.1
PARAMS = UKFParams(accel_sigma_mps2=5.4, velocity_tau_s=0.88)


def scenario(n_tracks: int, steps: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Synthetic truth and measurements for `n_tracks` tracks over `steps` steps."""
    rng = np.random.default_rng(seed)
    own = rng.uniform(0, 20, (n_tracks, 2))
    ang = rng.uniform(-np.pi, np.pi, n_tracks)
    rng_m = rng.uniform(2, 8, n_tracks)
    pos = own + np.stack([rng_m * np.cos(ang), rng_m * np.sin(ang)], 1)
    vel = rng.normal(0, 1.0, (n_tracks, 2))
    zr, zb, vr, mask = [], [], [], []
    for _ in range(steps):
        a = rng.normal(0, 2.0, (n_tracks, 2))
        pos = pos + vel * DT_S + a * DT_S ** 2 / 2
        vel = vel + a * DT_S
        d = np.hypot(*(pos - own).T)
        sd = 0.15 + 0.02 * d
        zr.append(d + sd * rng.standard_normal(n_tracks))
        zb.append(wrap_angle(np.arctan2(pos[:, 1] - own[:, 1], pos[:, 0] - own[:, 0])
                             + 0.05 * rng.standard_normal(n_tracks)))
        vr.append(sd ** 2)
        mask.append(rng.random(n_tracks) > 0.05)
    x0 = np.zeros((n_tracks, 4))
    x0[:, :2] = pos
    p0 = np.tile(np.diag([0.1, 0.1, 2.0, 2.0]), (n_tracks, 1, 1))
    return {"own": own, "zr": np.array(zr), "zb": np.array(zb), "vr": np.array(vr),
            "mask": np.array(mask), "x0": x0, "p0": p0}


def time_bank(bank: BatchedUKF | FilterpyUKFBank, sc: dict[str, np.ndarray],
              repeats: int) -> float:
    """Best-of-`repeats` seconds per (predict + update) step."""
    n = sc["x0"].shape[0]
    best = np.inf
    for _ in range(repeats):
        bank.set_state(np.ones(n, bool), sc["x0"], sc["p0"])
        t0 = time.perf_counter()
        for k in range(sc["zr"].shape[0]):
            bank.predict(DT_S)
            bank.update(sc["own"], sc["zr"][k], sc["zb"][k], sc["vr"][k], 0.05 ** 2,
                        sc["mask"][k])
        best = min(best, (time.perf_counter() - t0) / sc["zr"].shape[0])
    return best


def estimator_step_us(repeats: int) -> dict[str, float]:
    """µs per full `ukf` estimator step on the 5-robot classic world (20 pairs)."""
    from robopursuit.estimation import make_estimator
    from robopursuit.estimator_quality import record_episodes
    from robopursuit.world import load_world

    world = load_world("classic").with_overrides(game={"time_limit_s": 20.0})
    trace = record_episodes(world, 1)[0]
    out = {}
    backends = ["numpy", "numba"]
    for backend in backends:
        w = world.with_overrides(estimation={"ukf_backend": backend})
        est = make_estimator("ukf", w, np.random.default_rng(0))
        best = np.inf
        for _ in range(repeats + 1):  # the first pass warms up (numba loads its cache)
            est.reset(trace.own[0])
            est.update(trace.own[0], trace.measurements[0])
            t0 = time.perf_counter()
            for k in range(1, len(trace.own)):
                est.predict(trace.own[k], trace.dt_s)
                est.update(trace.own[k], trace.measurements[k])
                est.beliefs()
            best = min(best, (time.perf_counter() - t0) / (len(trace.own) - 1))
        out[backend] = best * 1e6
    return out


def ukf_rows(repeats: int, sizes: tuple[int, ...] = (20, 200, 2000)
             ) -> list[tuple[int, float, dict[str, float]]]:
    """(tracks, filterpy µs/track, {batched backend: µs/track}) for each size."""
    batched = ["numpy", "numba"]
    rows = []
    for n in sizes:
        steps_fp = max(3, 2000 // n)
        sc = scenario(n, max(steps_fp, 60))
        sc_fp = {**sc, **{k: sc[k][:steps_fp] for k in ("zr", "zb", "vr", "mask")}}
        fp = time_bank(FilterpyUKFBank(n, PARAMS), sc_fp, max(1, repeats // 2)) / n
        fast = {}
        for b in batched:
            bank = BatchedUKF(n, PARAMS, b)
            time_bank(bank, {**sc, "zr": sc["zr"][:2], "zb": sc["zb"][:2]}, 1)  # warm up
            fast[b] = time_bank(bank, sc, repeats) / n * 1e6
        rows.append((n, fp * 1e6, fast))
    return rows


def replay_step_us(world_name: str, estimators: list[str], episodes: int, repeats: int
                   ) -> dict[str, tuple[float, float, float]]:
    """Per estimator, µs of CPU time per control step (predict, update, beliefs + point_m)
    over `episodes` recorded baseline episodes of a world, best of `repeats` passes."""
    from robopursuit import load_world
    from robopursuit.estimation import make_estimator
    from robopursuit.estimator_quality import record_episodes

    world = load_world(world_name)
    traces = record_episodes(world, episodes)
    out = {}
    for name in estimators:
        best = (np.inf, np.inf, np.inf)
        for _ in range(repeats + 1):  # the first pass also compiles or loads the kernels
            spent = np.zeros(3)
            steps = 0
            for tr in traces:
                est = make_estimator(name, world, np.random.default_rng(tr.seed))
                est.reset(tr.own[0])
                est.update(tr.own[0], tr.measurements[0])
                for k in range(1, len(tr.own)):
                    a = time.process_time()
                    est.predict(tr.own[k], tr.dt_s)
                    b = time.process_time()
                    est.update(tr.own[k], tr.measurements[k])
                    c = time.process_time()
                    est.beliefs().point_m  # noqa: B018 - what behaviors read, timed
                    spent += (b - a, c - b, time.process_time() - c)
                    steps += 1
            us = tuple(1e6 * spent / steps)
            if sum(us) < sum(best):
                best = us
        out[name] = best
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="best of this many runs")
    parser.add_argument("--replay", metavar="WORLD", default=None,
                        help="time each estimator's step on recorded episodes of WORLD")
    parser.add_argument("--estimator", action="append", default=None,
                        help="with --replay: estimator to time (repeatable; default ukf "
                             "and particle)")
    parser.add_argument("--episodes", type=int, default=3, help="with --replay: episodes")
    args = parser.parse_args()
    if args.replay:
        names = args.estimator or ["ukf", "particle"]
        print(f"estimator step on recorded {args.replay} episodes ({args.episodes}), µs of "
              f"CPU time per control step, best of {args.repeats}\n\n| estimator | predict "
              "| update | beliefs + point_m | total |\n|---|---|---|---|---|")
        for name, (p, u, b) in replay_step_us(args.replay, names, args.episodes,
                                              args.repeats).items():
            print(f"| {name} | {p:.1f} | {u:.1f} | {b:.1f} | {p + u + b:.1f} |")
        return
    batched = ["numpy", "numba"]
    print(f"UKF, 4-D state, range/bearing, µs per track per step (predict + update); "
          f"best of {args.repeats}")
    header = f"{'tracks':>7} {'filterpy':>10}" + "".join(
        f" {b:>9} {'ratio':>7}" for b in batched)
    print(header)
    for n, fp, fast in ukf_rows(args.repeats):
        print(f"{n:>7d} {fp:>10.2f}" + "".join(f" {fast[b]:>9.3f} {fp / fast[b]:>6.0f}×"
                                               for b in batched))
    steps = estimator_step_us(args.repeats)
    print("ukf estimator, classic (5 robots, 20 pairs), µs per control step "
          "(predict + update + beliefs): "
          + ", ".join(f"{b} {us:.1f}" for b, us in steps.items()))


if __name__ == "__main__":
    main()
