"""The prediction benchmark on a small synthetic pedestrian file (the full run is `scaffold bench prediction`)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest


def _write_tracks(path):
    rows = []
    rng = np.random.default_rng(0)
    exits = [(0.0, 3.0), (12.0, 3.0), (6.0, 10.0)]
    pid = 0
    for start_frame in range(0, 600, 40):
        a, b = rng.choice(3, size=2, replace=False)
        start, end = np.array(exits[a]), np.array(exits[b])
        n = int(np.linalg.norm(end - start) / (1.2 * 0.4))
        pid += 1
        for k in range(n + 1):
            x, y = start + (end - start) * k / n + rng.normal(0, 0.03, 2)
            rows.append((start_frame + 10 * k, pid, x, y))
    rows.sort()
    path.write_text("\n".join(f"{f}\t{i}\t{x:.3f}\t{y:.3f}" for f, i, x, y in rows) + "\n")


@pytest.mark.process
def test_bench_on_a_pedestrian_file(tmp_path):
    data = tmp_path / "walkers.txt"
    _write_tracks(data)
    out = subprocess.run(
        [sys.executable, "-m", "scaffold_agents.cli", "bench", "prediction", "--json", "--no-sim", "--data", str(data)],
        capture_output=True, text=True, timeout=240,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    walkers = result["calibration"]["pedestrians"]["walkers"]
    for name in ("adaptive", "fixed_beta"):
        summary = walkers[name]
        assert summary["n_2s"] > 100
        assert 0.0 <= summary["coverage_2s"] <= 1.0 and summary["set_area_m2"] > 0
    # Straight walkers between three exits: the adaptive predictor covers them.
    assert walkers["adaptive"]["coverage_2s"] > 0.9
    assert len(walkers["goals"]) == 3
    assert result["pedestrians_coverage_2s_min"] == walkers["adaptive"]["coverage_2s"]


@pytest.mark.process
def test_bench_refuses_a_missing_file(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "scaffold_agents.cli", "bench", "prediction", "--no-sim", "--data", str(tmp_path / "nope.txt")],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode != 0
    assert "no such file" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.process
def test_bench_refuses_a_time_scale_that_is_not_a_positive_finite_number(tmp_path):
    data = tmp_path / "walkers.txt"
    _write_tracks(data)
    for bad in ("0", "-1.5", "nan", "inf"):
        out = subprocess.run(
            [sys.executable, "-m", "scaffold_agents.cli", "bench", "prediction", "--no-sim", "--data", str(data),
             "--time-scale", bad],
            capture_output=True, text=True, timeout=120,
        )
        assert out.returncode != 0, bad
        assert "--time-scale must be a finite number > 0" in out.stderr and "Traceback" not in out.stderr


def test_a_faster_replay_is_faster_people(tmp_path):
    from pathlib import Path

    from scaffold_agents.bench.prediction import load_pedestrians

    data = tmp_path / "walkers.txt"
    _write_tracks(data)
    _, normal = load_pedestrians(Path(data))
    _, fast = load_pedestrians(Path(data), time_scale=1.7)
    for pid, (times, xy) in normal.items():
        assert np.allclose(fast[pid][0], times / 1.7) and np.array_equal(fast[pid][1], xy)
