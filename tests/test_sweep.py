"""Sweeps: the grid, its validation, and the same results from every backend."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from robopursuit.sweep import SweepError, load_sweep, run_sweep

SPEC = '''
[sweep]
name = "tiny"
world = "small"
seeds = 2
eval_episodes = 2

[grid]
"sensor.range_sigma_m" = [0.1, 0.8]
"estimation.method" = ["raw", "truth"]
'''


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return path


def strip_timing(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("wall_s", "backend")}


def test_grid_points_and_jobs(tmp_path: Path) -> None:
    sweep = load_sweep(write(tmp_path, SPEC))
    assert len(sweep.points()) == 4 and len(sweep.jobs()) == 8
    config, seed = sweep.jobs()[-1]
    assert seed == 1
    assert config["overrides"] == {"sensor": {"range_sigma_m": 0.8},
                                   "estimation": {"method": "truth"}}


@pytest.mark.parametrize(("text", "pattern"), [
    (SPEC.replace('"sensor.range_sigma_m"', '"sensor.range_sigma"'), r"not a world key"),
    (SPEC.replace("[0.1, 0.8]", "[0.1, -0.8]"), r"range_sigma_m=-0.8.*range_sigma_m"),
    (SPEC.replace("seeds = 2", "seeds = 0"), r"\[sweep\] seeds"),
    (SPEC.replace("name =", "nam ="), r"\[sweep\] nam: unknown key"),
    (SPEC + "[extra]\n", r"unknown table \[extra\]"),
    ("[sweep\n", r"not valid TOML"),
    (SPEC.replace("eval_episodes = 2", "eval_episodes = 0"), r"\[sweep\] eval_episodes"),
    (SPEC.replace('world = "small"', 'world = "nowhere"'), r"\[sweep\] world: .*nowhere"),
    (SPEC + '[sweep.x]\n', r"\[sweep\] x: unknown key"),
    (SPEC.replace('name = "tiny"', 'name = "tiny"\npursuers = "clever"'),
     r"\[sweep\] pursuers: unknown controller 'clever'"),
])
def test_bad_sweep_files_are_named_errors(tmp_path: Path, text: str, pattern: str) -> None:
    with pytest.raises(SweepError, match=pattern):
        load_sweep(write(tmp_path, text))


def test_local_pool_equals_in_process(tmp_path: Path) -> None:
    sweep = load_sweep(write(tmp_path, SPEC))
    serial = run_sweep(sweep, workers=1, progress=False)
    pooled = run_sweep(sweep, workers=2, out_dir=tmp_path / "out", progress=False)
    assert strip_timing(serial) == strip_timing(pooled)
    assert {r["label"] for r in pooled["rows"]} == {
        f"sensor.range_sigma_m={s} estimation.method={m}"
        for s in (0.1, 0.8) for m in ("raw", "truth")}
    assert all(r["episodes"] == 4 for r in pooled["rows"])
    for name in ("summary.json", "results.md", "sweep.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0


def test_ray_backend_gives_the_local_results(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason='Ray is an optional extra: pip install "robopursuit[ray]"')
    sweep = load_sweep(write(tmp_path, SPEC.replace("seeds = 2", "seeds = 1")))
    local = run_sweep(sweep, workers=1, progress=False)
    remote = run_sweep(sweep, backend="ray", progress=False)
    assert strip_timing(remote) == strip_timing(local)


def test_sweep_cli(tmp_path: Path) -> None:
    spec = write(tmp_path, SPEC.replace("seeds = 2", "seeds = 1"))
    out = tmp_path / "runs"
    proc = subprocess.run([sys.executable, "-m", "robopursuit.cli", "sweep", str(spec), "--out",
                           str(out), "--workers", "1"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "| sensor.range_sigma_m | estimation.method |" in proc.stdout
    assert len(json.loads((out / "summary.json").read_text())["rows"]) == 4
    bad = subprocess.run([sys.executable, "-m", "robopursuit.cli", "sweep",
                          str(tmp_path / "missing.toml")], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "file not found" in bad.stderr and "Traceback" not in bad.stderr


def test_one_episode_per_point_gives_strict_json_and_no_nan(tmp_path: Path) -> None:
    sweep = load_sweep(write(tmp_path, SPEC.replace("seeds = 2", "seeds = 1").replace(
        "eval_episodes = 2", "eval_episodes = 1")))
    run_sweep(sweep, workers=1, out_dir=tmp_path / "out", progress=False)

    def reject(constant: str) -> None:
        raise AssertionError(f"{constant} in JSON output")

    summary = json.loads((tmp_path / "out" / "summary.json").read_text(),
                         parse_constant=reject)
    assert all(r["score_ci95"] is None for r in summary["rows"])
    assert "nan" not in (tmp_path / "out" / "results.md").read_text()
    assert len(list((tmp_path / "out" / "jobs").glob("*/result.json"))) == 4
