"""The table cache: keyed, atomic, never trusting a bad file, safe for processes starting together."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from scaffold_agents.robot.fastrack.tables import axes_from_arrays, solution_arrays, table_key
from scaffold_agents.robot.fastrack.tracking_error_bound import SolverSettings, compute_solution
from scaffold_agents.robot.teb_cache import cache_path, default_cache_dir, load_or_compute
from tests.conftest import ROOT

FAST = SolverSettings(grid_points=61, min_periods=2.0, max_periods=3.0)  # the cache does not care how good the tables are


def test_default_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SCAFFOLD_CACHE_DIR", str(tmp_path))
    assert default_cache_dir() == tmp_path / "fastrack"
    monkeypatch.delenv("SCAFFOLD_CACHE_DIR")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "scaffold-agents" / "fastrack"


def test_the_tables_go_to_arrays_and_back_without_a_file(paper_params):
    solution = compute_solution(paper_params, FAST)
    key = table_key(paper_params, FAST)
    arrays = solution_arrays(solution, key)
    axes, compute_s = axes_from_arrays(arrays, paper_params, key)
    assert compute_s == solution.compute_s and len(axes) == 2
    for a, b in zip(solution.axes, axes):
        np.testing.assert_array_equal(a.hold_values, b.hold_values)
        np.testing.assert_array_equal(a.controls, b.controls)
        assert (a.level, a.bound_terms, a.grid, a.game) == (b.level, b.bound_terms, b.grid, b.game)
    other = dataclasses.replace(paper_params, planner_speed_mps=0.3)
    with pytest.raises(ValueError, match="other parameters"):
        axes_from_arrays(arrays, other, table_key(other, FAST))
    arrays["controls_0"] = arrays["controls_0"][:-1]
    with pytest.raises(ValueError, match="shape"):
        axes_from_arrays(arrays, paper_params, key)


def test_miss_then_hit_gives_the_same_solution(paper_params, tmp_path):
    first = load_or_compute(paper_params, cache_dir=tmp_path, settings=FAST, margin_m=0.01)
    assert first.extra["cache"] == "miss" and not first.loaded_from_cache
    second = load_or_compute(paper_params, cache_dir=tmp_path, settings=FAST, margin_m=0.01)
    assert second.loaded_from_cache and second.extra["cache"] == "hit"
    assert second.cache_path == first.cache_path
    np.testing.assert_array_equal(second.tracking_error_bound_m, first.tracking_error_bound_m)
    for a, b in zip(first.axes, second.axes):
        np.testing.assert_array_equal(a.hold_values, b.hold_values)
        assert a.level == b.level and a.bound_terms == b.bound_terms
    assert second.compute_s == pytest.approx(first.compute_s)
    # The margin is added on top and is not part of the key.
    third = load_or_compute(paper_params, cache_dir=tmp_path, settings=FAST, margin_m=0.05)
    assert third.loaded_from_cache
    np.testing.assert_allclose(third.tracking_error_bound_m - first.tracking_error_bound_m, 0.04)
    assert not list(tmp_path.glob("*.tmp"))


def test_other_parameters_get_another_file(paper_params, tmp_path):
    other = dataclasses.replace(paper_params, disturbance_velocity_mps=0.25)
    assert cache_path(paper_params, FAST, tmp_path) != cache_path(other, FAST, tmp_path)
    assert cache_path(paper_params, FAST, tmp_path) != cache_path(paper_params, SolverSettings(), tmp_path)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "other_key", "nan"])
def test_a_bad_file_is_recomputed_not_trusted(paper_params, tmp_path, damage):
    good = load_or_compute(paper_params, cache_dir=tmp_path, settings=FAST)
    path = cache_path(paper_params, FAST, tmp_path)
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"not a numpy file")
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "other_key":
        other = dataclasses.replace(paper_params, planner_speed_mps=0.3)
        load_or_compute(other, cache_dir=tmp_path, settings=FAST)
        shutil.copy(cache_path(other, FAST, tmp_path), path)
    elif damage == "nan":
        with np.load(path) as arrays:
            content = {k: arrays[k] for k in arrays.files}
        content["hold_values_0"] = content["hold_values_0"].copy()
        content["hold_values_0"][0, 0, 0] = np.nan
        with open(path, "wb") as handle:
            np.savez(handle, **content)
    again = load_or_compute(paper_params, cache_dir=tmp_path, settings=FAST)
    assert not again.loaded_from_cache and again.extra["cache"] == "corrupt"
    np.testing.assert_array_equal(again.tracking_error_bound_m, good.tracking_error_bound_m)
    assert load_or_compute(paper_params, cache_dir=tmp_path, settings=FAST).loaded_from_cache


CHILD = """
import json, sys
from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.fastrack.tables import axes_from_arrays, solution_arrays, table_key
from scaffold_agents.robot.fastrack.tracking_error_bound import SolverSettings, compute_solution
from scaffold_agents.robot.teb_cache import load_or_compute
params = FastrackParams(**json.loads(sys.argv[1]))
s = load_or_compute(params, cache_dir=sys.argv[2], settings=SolverSettings(grid_points=61, min_periods=2.0, max_periods=3.0))
print(json.dumps({"teb": list(s.tracking_error_bound_m), "cache": s.extra["cache"]}))
"""


@pytest.mark.process
def test_processes_starting_together_agree(paper_params, tmp_path, spawn):
    args = [sys.executable, "-c", CHILD, json.dumps(dataclasses.asdict(paper_params)), str(tmp_path)]
    procs = [spawn(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
    results = []
    for proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert all(r["teb"] == results[0]["teb"] for r in results)
    # Every one either computed it or read a complete file; none found a broken one.
    assert all(r["cache"] in ("miss", "hit") for r in results)
    assert not list(tmp_path.glob("*.tmp"))
    assert load_or_compute(paper_params, cache_dir=tmp_path, settings=FAST).loaded_from_cache
