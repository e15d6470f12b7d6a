"""``scaffold teb`` and ``scaffold bench teb``, end to end through the CLI."""

from __future__ import annotations

import json

from scaffold_agents.cli import main
from tests.conftest import ROOT

PAPER = str(ROOT / "deploy" / "paper.toml")


def test_teb_prints_the_bound_then_loads_it_from_cache(tmp_path, capsys):
    assert main(["teb", "--fleet", PAPER, "--cache-dir", str(tmp_path), "--json"]) == 0
    out = capsys.readouterr().out
    assert "robot type crazyflie (robots cf1, cf2, cf3, cf4, cf5)" in out
    assert "TEB half-widths" in out and "computed in" in out and str(tmp_path) in out
    first = json.loads(out.strip().splitlines()[-1])["crazyflie"]
    assert main(["teb", "--fleet", PAPER, "--robot", "cf3", "--cache-dir", str(tmp_path), "--json"]) == 0
    out = capsys.readouterr().out
    assert "loaded from cache in" in out
    second = json.loads(out.strip().splitlines()[-1])["crazyflie"]
    assert second["teb_m"] == first["teb_m"] and second["loaded_from_cache"]
    assert second["load_s"] < 0.5


def test_teb_errors_are_one_line(tmp_path, capsys):
    assert main(["teb", "--fleet", str(tmp_path / "missing.toml")]) == 2
    assert main(["teb", "--fleet", PAPER, "--robot", "nobody", "--cache-dir", str(tmp_path)]) == 2
    assert main(["teb", "--fleet", PAPER, "--type", "blimp", "--cache-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("scaffold teb: error: ") for line in err)


def test_bench_reports_every_figure(capsys):
    assert main(["bench", "teb", "--json", "--episodes", "40", "--duration", "0.5", "--skip-pde"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("teb_m", "analytic_m", "compute_s", "max_error_ratio", "mc_control_steps", "controller_call_us_p50"):
        assert key in result
    assert len(result["teb_m"]) == len(result["analytic_m"]) == len(result["max_error_ratio"]) == 3
    assert all(t >= a for t, a in zip(result["teb_m"], result["analytic_m"]))
    assert result["mc_control_steps"] == 40 * 50
