"""One side-by-side table of robopursuit's speed on this machine, from one run.

    python tools/bench.py [--seconds 3] [--repeats 3] [--mpe2-python PATH]
    python tools/bench.py --only ukf,particle     # just those loop rows (a quick A/B)

Rows: control steps per second on `classic` with baseline robots (no estimation, `ukf`,
`grid`) and with learning pursuers (features, behavior selection and TD updates included);
the same world with 8, 16 and 32 pursuers (and 19 + 1 = 20 robots) to show how the cost
grows with the number of (observer, target) pairs; the batched UKF against filterpy's
per-track loop; MPE2's `simple_tag` (whichever version the installed MPE2 ships, v4 or
v3; PettingZoo parallel API, random actions, 4 adversaries + 1 good agent) as the nearest
peer, when `mpe2` is importable here or in the interpreter given by `--mpe2-python` (it
pins pygame-ce, which replaces pygame's files, so keep it in a separate virtual
environment); and training episodes per second.

Env rows (random actions, same run): the core loop with `pursuer_0` given random moves
(`Simulation.step(commands=...)`, the other robots the world's baselines), the same
through `robopursuit/PursuerMotion-v0` (what the env adds: encoding, info), the motion
ParallelEnv with every robot an agent, and `gym.make_vec` of PursuerMotion-v0 with 2
async workers against 1 sync env (env steps per second summed over the sub-envs).

Each figure is the median over `--repeats` runs of at least `--seconds` of stepping. The
machine may be shared: read the ratios, which come from the same run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_estimation

from robopursuit import Simulation, load_world
from robopursuit.navigation import navigation_grid
from robopursuit.world import World

MPE2_SNIPPET = r"""
import importlib, json, sys, time
import numpy as np
for name in ("simple_tag_v4", "simple_tag_v3"):  # MPE2 1.2 ships v4 only; older, v3
    try:
        simple_tag = importlib.import_module("mpe2." + name)
        break
    except ImportError:
        continue
else:
    raise SystemExit("mpe2 has no simple_tag_v4 or simple_tag_v3")
env = simple_tag.parallel_env(num_good=1, num_adversaries=4, num_obstacles=2,
                              max_cycles=10**9, continuous_actions=False)
seconds, repeats = float(sys.argv[1]), int(sys.argv[2])
rates = []
for r in range(repeats):
    env.reset(seed=r)
    rng = np.random.default_rng(r)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        actions = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        env.step(actions)
        n += 1
    rates.append(n / (time.perf_counter() - start))
print(json.dumps({"version": name, "steps_per_s": sorted(rates)[len(rates) // 2]}))
"""


def crowd(world: World, pursuers: int) -> World:
    """`world` with `pursuers` pursuers on free cells spread away from the evader."""
    nav = navigation_grid(world.arena)
    evader = np.asarray(world.robots[world.evader_index].start_m)
    far = nav.distance_m[nav.cell_of(evader)] >= 4 * world.arena.cell_m
    cells = nav.free_centres_m[far]
    pick = np.linspace(0, len(cells) - 1, pursuers).round().astype(int)
    if len(np.unique(pick)) < pursuers:
        raise SystemExit(f"{world.name} has only {len(cells)} free cells for {pursuers} pursuers")
    return world.with_overrides(pursuers={"count": pursuers, "starts": cells[pick].tolist()})


def steps_per_second(make: Callable[[], Simulation], seconds: float, repeats: int) -> float:
    """Median control steps/s of whole episodes (a fresh simulation per repeat)."""
    rates = []
    for r in range(repeats):
        sim = make()
        sim.run_episode(seed=10_000 + r)  # warm up: caches, compiled kernels
        n, seed, start = 0, r * 1000, time.perf_counter()
        while time.perf_counter() - start < seconds:
            n += sim.run_episode(seed=seed).steps
            seed += 1
        rates.append(n / (time.perf_counter() - start))
    return statistics.median(rates)


def episodes_per_second(make: Callable[[], Simulation], seconds: float, repeats: int
                        ) -> float:
    """Median training episodes/s (learners keep learning across the episodes)."""
    rates = []
    for r in range(repeats):
        sim = make()
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            sim.run_episode(seed=r * 1000 + n)
            n += 1
        rates.append(n / (time.perf_counter() - start))
    return statistics.median(rates)


def mpe2_steps_per_second(python: str | None, seconds: float, repeats: int
                          ) -> tuple[str, float] | None:
    """(simple_tag version, its steps/s) of the installed MPE2, or None without mpe2."""
    interpreter = python or sys.executable
    proc = subprocess.run([interpreter, "-c", MPE2_SNIPPET, str(seconds), str(repeats)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        return None
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    return str(out["version"]), float(out["steps_per_s"])


def timed(step: Callable[[], int], seconds: float, repeats: int) -> float:
    """Median rate of `step()` calls (each returns how many steps it made) per second."""
    rates = []
    for _ in range(repeats):
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            n += step()
        rates.append(n / (time.perf_counter() - start))
    return statistics.median(rates)


def env_rates(world: World, seconds: float, repeats: int) -> dict[str, float]:
    """Steps/s of the env rows (random actions): core loop, gymnasium env, ParallelEnv,
    and make_vec sync (1 env) and async (2 workers)."""
    import gymnasium as gym

    from robopursuit.envs import MotionParallelEnv

    rng = np.random.default_rng(0)
    env = gym.make("robopursuit/PursuerMotion-v0", world=world)
    sim = env.unwrapped.sim  # pursuer_0 driven by the caller, the others the world's
    sim.reset(0)

    def core() -> int:
        if sim.step(commands={0: int(rng.integers(5))}).done:
            sim.reset()
        return 1

    env.reset(seed=0)

    def single() -> int:
        *_, terminated, truncated, _ = env.step(int(rng.integers(5)))
        if terminated or truncated:
            env.reset()
        return 1

    par = MotionParallelEnv(world)
    par.reset(seed=0)

    def parallel() -> int:
        par.step({a: int(rng.integers(5)) for a in par.agents})
        if not par.agents:
            par.reset()
        return 1

    for f in (core, single, parallel):  # warm up
        for _ in range(50):
            f()
    rates = {"core": timed(core, seconds, repeats), "env": timed(single, seconds, repeats),
             "parallel": timed(parallel, seconds, repeats)}
    for mode, n in (("sync", 1), ("async", 2)):
        venv = gym.make_vec("robopursuit/PursuerMotion-v0", num_envs=n,
                            vectorization_mode=mode, world=world)
        venv.reset(seed=0)

        def vector(venv=venv, n=n) -> int:
            venv.step(rng.integers(5, size=n))
            return n

        for _ in range(20):
            vector()
        rates[f"vec_{mode}"] = timed(vector, seconds, repeats)
        venv.close()
    return rates


def print_env_rows(envs: dict[str, float], mpe2: tuple[str, float] | None) -> None:
    """The env rows' table (`env_rates`), the ParallelEnv against MPE2 when measured."""
    print("\n| through the envs (random actions, ukf) | steps/s | ratio |")
    print("|---|---|---|")
    print(f"| core loop, pursuer_0 given random moves | {envs['core']:,.0f} | 1.00× |")
    print(f"| robopursuit/PursuerMotion-v0 `env.step` | {envs['env']:,.0f} | "
          f"an env step takes {envs['core'] / envs['env']:.2f}× a core step |")
    name, rate = mpe2 if mpe2 is not None else ("", 0.0)
    vs_mpe2 = f"{envs['parallel'] / rate:.2f}× MPE2 {name}" if mpe2 else "–"
    print(f"| MotionParallelEnv, every robot an agent | {envs['parallel']:,.0f} | {vs_mpe2} |")
    print(f"| make_vec PursuerMotion-v0, 1 env, sync | {envs['vec_sync']:,.0f} | 1.00× |")
    print(f"| make_vec PursuerMotion-v0, 2 envs, async | {envs['vec_async']:,.0f} | "
          f"{envs['vec_async'] / envs['vec_sync']:.2f}× sync |")


def only_rows(name: str, estimators: list[str], seconds: float, repeats: int) -> None:
    """`--only`: the loop rows of these estimators, baselines and learning pursuers, with
    steps per second of wall time and of this process's CPU time (on a shared machine the
    CPU rate moves less with the other processes' load; read the ratios either way)."""
    base = load_world(name)
    learning = base.with_overrides(pursuers={"controller": "learning"})
    print(f"robopursuit loop rows on {base.name} (median of {repeats} runs of >= {seconds:g} s)"
          "\n\n| configuration | estimator | steps/s | µs/step | steps per CPU-s |"
          "\n|---|---|---|---|---|")
    for est in estimators:
        for label, world in (("baselines", base), ("learning pursuers (features + selection "
                                                   "+ TD)", learning)):
            walls, cpus = [], []
            for r in range(repeats):
                sim = Simulation(world, estimator=est)
                sim.run_episode(seed=10_000 + r)  # warm up: caches, compiled kernels
                n, seed = 0, r * 1000
                start, cpu = time.perf_counter(), time.process_time()
                while time.perf_counter() - start < seconds:
                    n += sim.run_episode(seed=seed).steps
                    seed += 1
                walls.append(n / (time.perf_counter() - start))
                cpus.append(n / (time.process_time() - cpu))
            rate, cpu_rate = statistics.median(walls), statistics.median(cpus)
            print(f"| {base.name}, {label} | {est} | {rate:,.0f} | {1e6 / rate:,.0f} "
                  f"| {cpu_rate:,.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="classic")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--mpe2-python", default=None,
                        help="interpreter that has mpe2 installed (default: this one)")
    parser.add_argument("--json", action="store_true", help="also print the rows as JSON")
    parser.add_argument("--skip-ukf", action="store_true",
                        help="leave out the filterpy comparison (it takes about a minute)")
    parser.add_argument("--envs-only", action="store_true",
                        help="only the env rows and MPE2 (skip the loop and UKF rows)")
    parser.add_argument("--only", metavar="E1,E2", default=None,
                        help="only the world's loop rows (baselines and learning pursuers) "
                             "with these estimators, e.g. ukf,particle: a quick A/B")
    args = parser.parse_args()
    if args.only:
        only_rows(args.world, args.only.split(","), args.seconds, args.repeats)
        return
    if args.envs_only:
        world = load_world(args.world)
        result = mpe2_steps_per_second(args.mpe2_python, args.seconds, args.repeats)
        print_env_rows(env_rates(world, args.seconds, args.repeats), result)
        return
    base = load_world(args.world)
    learning = base.with_overrides(pursuers={"controller": "learning"})
    secs, reps = args.seconds, args.repeats

    rows: list[dict[str, object]] = []

    def add(label: str, world: World, estimator: str, rate: float) -> None:
        n = world.n_robots
        rows.append({"configuration": label, "robots": n, "pairs": n * (n - 1),
                     "estimator": estimator, "steps_per_s": rate})

    def loop(world: World, estimator: str) -> float:
        return steps_per_second(lambda: Simulation(world, estimator=estimator), secs, reps)

    add(f"{base.name}, baselines, no estimation", base, "truth", loop(base, "truth"))
    add(f"{base.name}, baselines", base, "ukf", loop(base, "ukf"))
    add(f"{base.name}, baselines", base, "grid", loop(base, "grid"))
    add(f"{base.name}, learning pursuers (features + selection + TD)", learning, "ukf",
        loop(learning, "ukf"))
    add(f"{base.name}, baselines", base, "particle", loop(base, "particle"))
    add(f"{base.name}, learning pursuers (features + selection + TD)", learning, "particle",
        loop(learning, "particle"))
    for k in (8, 16, 19, 32):
        w = crowd(base, k)
        add(f"{base.name}, {k} pursuers + 1 evader, baselines", w, "ukf", loop(w, "ukf"))
    mpe2_result = mpe2_steps_per_second(args.mpe2_python, secs, reps)
    mpe2_name, mpe2 = mpe2_result if mpe2_result is not None else ("simple_tag", None)
    envs = env_rates(base, secs, reps)
    train = episodes_per_second(lambda: Simulation(learning, estimator="ukf"), secs, reps)
    ukf_rows = bench_estimation.ukf_rows(reps) if not args.skip_ukf else []

    reference = rows[0]["steps_per_s"]
    print(f"robopursuit benchmark on {base.name} (median of {reps} runs of >= {secs:g} s; "
          f"ratios from this run)\n")
    print("| configuration | estimator | robots | (observer, target) pairs | steps/s "
          "| µs/step | µs per pair-step | vs no estimation |")
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        rate = float(row["steps_per_s"])  # type: ignore[arg-type]
        pairs = int(row["pairs"])  # type: ignore[call-overload]
        print(f"| {row['configuration']} | {row['estimator']} | {row['robots']} | {pairs} "
              f"| {rate:,.0f} | {1e6 / rate:,.0f} | {1e6 / rate / pairs:.1f} "
              f"| {rate / reference:.2f}× |")
    if mpe2 is not None:
        print(f"| MPE2 {mpe2_name}, random actions (no estimation at all) | – | 5 | – "
              f"| {mpe2:,.0f} | {1e6 / mpe2:,.0f} | – | {mpe2 / reference:.2f}× |")
    else:
        print("| MPE2 simple_tag | not installed here: pass --mpe2-python | | | | | | |")
    print_env_rows(envs, mpe2_result)
    print(f"\ntraining on {base.name} (learning pursuers, ukf): {train:.2f} episodes/s")
    full = next(float(r["steps_per_s"]) for r in rows  # type: ignore[arg-type]
                if str(r["configuration"]).startswith(f"{base.name}, learning"))
    if mpe2 is not None:
        print(f"full loop (ukf + learning pursuers) / MPE2 simple_tag: {full / mpe2:.2f}×")
    print(f"full loop / no estimation and no learning: {full / reference:.2f}× "
          f"({reference / full:.2f}× slower)")
    if ukf_rows:
        impls = list(ukf_rows[0][2])
        print("\n| UKF tracks | filterpy per-track loop (µs/track) | "
              + " | ".join(f"batched {b} (µs/track) | ratio" for b in impls) + " |")
        print("|---|---|" + "---|---|" * len(impls))
        for n_tracks, t_ref, fast in ukf_rows:
            print(f"| {n_tracks} | {t_ref:.1f} | " + " | ".join(
                f"{fast[b]:.2f} | {t_ref / fast[b]:.0f}×" for b in impls) + " |")
    if args.json:
        print(json.dumps({"rows": rows, "mpe2": mpe2, "mpe2_version": mpe2_name,
                          "envs": envs, "train_episodes_per_s": train, "ukf": ukf_rows}))


if __name__ == "__main__":
    main()
