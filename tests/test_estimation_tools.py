"""Calibration (closed-form MLE), evaluation (RMSE/NEES/NIS), the CLI commands, wiring."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from robopursuit.calibration import fit_random_walk, fit_velocity_model
from robopursuit.cli import main
from robopursuit.estimation import ESTIMATOR_FACTORIES
from robopursuit.estimator_quality import (
    EpisodeTrace,
    chi2_interval,
    evaluate,
    nees,
    record_episodes,
)
from robopursuit.sensors import Measurements, OwnState
from robopursuit.simulation import Simulation
from robopursuit.world import ESTIMATORS, SCHEMA

DT = 0.1


def _trace(pos: np.ndarray, vel: np.ndarray, seen: np.ndarray,
           respawned: np.ndarray | None = None) -> EpisodeTrace:
    k1, n = pos.shape[:2]
    meas = []
    for k in range(k1):
        status = np.where(seen[k], 0, 4).astype(np.int8)
        np.fill_diagonal(status, 1)
        nan = np.full((n, n), np.nan)
        meas.append(Measurements(nan, nan, nan, 0.05, status))
    own = tuple(OwnState(pos[k], vel[k]) for k in range(k1))
    resp = np.zeros((k1, n), bool) if respawned is None else respawned
    return EpisodeTrace(0, DT, own, tuple(meas), pos, vel, resp)


def test_velocity_model_fit_recovers_decay_and_acceleration_sigma() -> None:
    rng = np.random.default_rng(0)
    phi, sigma_a, k, n = 0.85, 3.0, 4000, 3
    vel = np.zeros((k, n, 2))
    for t in range(1, k):
        vel[t] = phi * vel[t - 1] + sigma_a * DT * rng.standard_normal((n, 2))
    pos = np.cumsum(vel * DT, axis=0)
    resp = np.zeros((k, n), bool)
    vel[2000, 1] = 50.0  # a teleport-like jump, flagged as a respawn ...
    resp[2000, 1] = True
    resp[2001, 1] = True  # ... and the step out of it
    phi_hat, sa_hat, cv_hat, gain, used = fit_velocity_model(
        [_trace(pos, vel, np.ones((k, n, n), bool), resp)])
    assert phi_hat == pytest.approx(phi, abs=0.01)
    assert sa_hat == pytest.approx(sigma_a, rel=0.02)
    assert cv_hat > sa_hat and gain > 0
    assert used == (k - 1) * n - 2


def test_random_walk_fit_uses_the_intervals_between_sightings() -> None:
    rng = np.random.default_rng(1)
    sigma, k, n = 1.3, 3000, 3
    pos = np.cumsum(sigma * DT * rng.standard_normal((k, n, 2)), axis=0)
    seen = rng.random((k, n, n)) < 0.6
    s_hat, m = fit_random_walk([_trace(pos, np.zeros_like(pos), seen)])
    assert s_hat == pytest.approx(sigma, rel=0.03)
    assert m > 0.5 * k * n * (n - 1)


def test_nees_and_chi2_interval() -> None:
    rng = np.random.default_rng(2)
    a = rng.normal(size=(50, 2, 2))
    cov = a @ np.swapaxes(a, 1, 2) + np.eye(2) * 0.1
    e = rng.normal(size=(50, 2))
    np.testing.assert_allclose(nees(e, cov), np.einsum("ki,kij,kj->k", e, np.linalg.inv(cov), e))
    lo, hi = chi2_interval(2)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 2)) and hi == pytest.approx(7.3778, abs=1e-4)


def test_evaluation_scores_every_estimator_on_the_same_samples(small) -> None:
    world = small.with_overrides(game={"time_limit_s": 15.0})
    traces = record_episodes(world, 2, seed=3)
    reports = {r.estimator: r for r in evaluate(world, ["raw", "polar", "ukf", "grid"], traces)}
    assert len({r.samples for r in reports.values()}) == 1
    for r in reports.values():
        assert r.samples > 0 and np.isfinite(r.rmse_m) and np.isfinite(r.nees_mean)
        assert 0 <= r.nees_in_bound <= 1
    assert math.isnan(reports["raw"].nis_mean)
    assert reports["ukf"].nis_samples > 0 and np.isfinite(reports["ukf"].nis_mean)


def test_on_open_the_ukf_beats_raw_and_is_consistent(worlds) -> None:
    """The acceptance figure of issue 3, on a few episodes (docs/results.md has 20)."""
    world = worlds["open"]
    traces = record_episodes(world, 3, seed=100)
    raw, ukf = evaluate(world, ["raw", "ukf"], traces)
    assert ukf.rmse_m < raw.rmse_m
    assert ukf.rmse_seen_m < 0.85 * raw.rmse_seen_m
    assert ukf.nees_in_bound >= 0.90
    assert ukf.nis_in_bound >= 0.90


def test_estimate_command_prints_json_per_estimator(capsys) -> None:
    code = main(["estimate", "small", "--episodes", "1", "--seed", "2", "--estimator", "ukf",
                 "--estimator", "raw", "--json"])
    assert code == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert [d["estimator"] for d in lines] == ["ukf", "raw"]
    assert lines[1]["nis_mean"] is None and lines[0]["nis_mean"] > 0


def test_calibrate_command_prints_a_snippet_that_loads(capsys, small) -> None:
    assert main(["calibrate", "small", "--episodes", "1", "--seed", "4"]) == 0
    out = capsys.readouterr().out
    snippet = out[out.index("[estimation]"):]
    table = tomllib.loads(snippet)["estimation"]
    assert set(table) == {"ukf_accel_sigma_mps2", "ukf_velocity_tau_s", "polar_sigma_mps",
                          "grid_sigma_mps", "particle_speed_tau_s", "particle_speed_sigma_mps2",
                          "particle_turn_weight", "particle_reverse_weight"}
    world = small.with_overrides(estimation=table)
    assert world.params["estimation"]["polar_sigma_mps"] == table["polar_sigma_mps"]


def test_estimate_command_from_the_shell() -> None:
    done = subprocess.run([sys.executable, "-m", "robopursuit.cli", "estimate", "small",
                           "--episodes", "1", "--estimator", "polar"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "| small | polar |" in done.stdout



def test_commands_report_bad_input_with_status_2(capsys) -> None:
    assert main(["estimate", "no-such-world"]) == 2
    assert main(["calibrate", "no-such-world", "--episodes", "1"]) == 2
    assert "no-such-world" in capsys.readouterr().err


def test_registry_matches_the_world_choices_and_ukf_is_the_default(worlds) -> None:
    assert {*ESTIMATOR_FACTORIES, "truth"} == set(ESTIMATORS)
    assert SCHEMA["estimation"]["method"].default == "ukf"
    assert worlds["classic"].params["estimation"]["method"] == "ukf"
    for key, param in SCHEMA["estimation"].items():
        assert key in worlds["classic"].params["estimation"] and param.doc


@pytest.mark.parametrize("name", sorted(ESTIMATOR_FACTORIES))
def test_every_estimator_drives_a_simulation_deterministically(small, name: str) -> None:
    world = small.with_overrides(game={"time_limit_s": 6.0})
    runs = []
    for _ in range(2):
        sim = Simulation(world, seed=7, estimator=name)
        rec = sim.reset(7)
        means = [rec.beliefs.mean_m]
        while not rec.done:
            rec = sim.step()
            means.append(rec.beliefs.mean_m)
            assert np.isfinite(rec.beliefs.cov_m2).all()
        runs.append(np.stack(means))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_the_error_by_age_tool_splits_every_sample_once(capsys, monkeypatch) -> None:
    """tools/estimation_by_age.py (the table of where the error comes from, docs/results.md)."""
    import runpy

    tool = Path(__file__).resolve().parent.parent / "tools" / "estimation_by_age.py"
    ages = runpy.run_path(str(tool))["ages_s"]
    seen = np.zeros((5, 2, 2), dtype=bool)
    seen[1, 0, 1] = seen[3, 0, 1] = True
    assert ages(seen, 0.5)[:, 0, 1].tolist() == [np.inf, 0.0, 0.5, 0.0, 0.5]
    monkeypatch.setattr(sys, "argv", [str(tool), "--world", "small", "--episodes", "1",
                                      "--estimator", "ukf", "--estimator", "raw"])
    runpy.run_path(str(tool), run_name="__main__")
    rows = [line.split(" | ") for line in capsys.readouterr().out.splitlines()
            if line.startswith("| ") and "%" in line]
    assert len(rows) == 5
    assert sum(float(r[1].rstrip(" %")) for r in rows) == pytest.approx(100.0, abs=0.3)
    assert sum(float(r[-1].rstrip(" %|")) for r in rows) == pytest.approx(100.0, abs=0.3)
