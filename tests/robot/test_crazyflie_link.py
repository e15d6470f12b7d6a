"""The robot's cflib link against the simulated lab over UDP: the TOC cache and the connect time.

The lab counts the TOC requests it receives (its own observation of the
protocol); cflib is the real, unmodified one.
"""

from __future__ import annotations

import argparse
import logging
import subprocess
from pathlib import Path

import pytest

from scaffold_agents.robot.crazyflie_link import (
    CrazyflieLink,
    TocCacheError,
    default_toc_cache_dir,
    prepare_toc_cache,
)
from scaffold_agents.robot.process import add_arguments, toc_cache_from_args
from tests.conftest import PYTHON, ROOT
from tests.sim.conftest import fleet_toml, lab_factory, make_fleet, udp_ports  # noqa: F401 (fixture)

pytestmark = pytest.mark.timeout(60)


def _connect_and_count(uri: str, cache_dir: str | None, firmware) -> tuple[int, int, float]:
    """One connect of the robot's link: (TOC item requests, TOC info requests, connect_s)."""
    items, infos = firmware.toc_item_requests, firmware.toc_info_requests
    link = CrazyflieLink(uri, cache_dir=cache_dir, connect_timeout_s=10.0)
    try:
        link.connect()
        connect_s = link.health().connect_s
    finally:
        link.close()
    return firmware.toc_item_requests - items, firmware.toc_info_requests - infos, connect_s


def _robot_args(*extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(["--fleet", "unused.toml", "--id", "cf1", *extra])


def test_second_connect_reads_the_toc_from_the_cache(lab_factory, tmp_path, caplog, monkeypatch):  # noqa: F811
    fleet = make_fleet(1)
    lab = lab_factory(fleet)
    fw = lab.core.firmwares[0]
    toc_size = len(fw.log_toc) + len(fw.param_toc)
    # What `scaffold robot` gives its link without options: the per-user default, created.
    monkeypatch.setenv("SCAFFOLD_CACHE_DIR", str(tmp_path / "not" / "yet"))
    cache = toc_cache_from_args(_robot_args())
    assert cache == str(tmp_path / "not" / "yet" / "cflib-toc") and Path(cache).is_dir()
    uri = fleet.robots[0].uri
    caplog.set_level(logging.INFO, logger="scaffold.link")

    items, infos, first_s = _connect_and_count(uri, cache, fw)
    assert items >= toc_size and infos == 2  # downloaded, item by item
    assert sorted(p.name for p in Path(cache).iterdir()) == sorted(
        f"{crc:08X}.json" for crc in (fw.log_toc.crc, fw.param_toc.crc))

    items, infos, second_s = _connect_and_count(uri, cache, fw)
    assert items == 0, f"the second connect downloaded {items} TOC items"
    assert infos == 2  # only the CRCs were asked for
    assert 0.0 < second_s < 10.0 and 0.0 < first_s < 10.0
    assert not [r for r in caplog.records if "Could not save cache" in r.getMessage()]
    assert any("connected to" in r.getMessage() and " s (TOC cache:" in r.getMessage() for r in caplog.records)


def test_without_a_cache_every_connect_downloads_the_toc(lab_factory, tmp_path):  # noqa: F811
    fleet = make_fleet(1)
    fw = lab_factory(fleet).core.firmwares[0]
    toc_size = len(fw.log_toc) + len(fw.param_toc)
    assert toc_cache_from_args(_robot_args("--no-toc-cache")) is None
    assert toc_cache_from_args(_robot_args("--toc-cache", str(tmp_path / "mine"))) == str(tmp_path / "mine")
    for _ in range(2):
        items, _, _ = _connect_and_count(fleet.robots[0].uri, None, fw)
        assert items >= toc_size


def test_default_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SCAFFOLD_CACHE_DIR", str(tmp_path / "s"))
    assert default_toc_cache_dir() == tmp_path / "s" / "cflib-toc"
    monkeypatch.delenv("SCAFFOLD_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert default_toc_cache_dir() == tmp_path / "x" / "scaffold-agents" / "cflib-toc"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # invalid per the XDG spec: ignored
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_toc_cache_dir() == tmp_path / "home" / ".cache" / "scaffold-agents" / "cflib-toc"


def test_a_cache_dir_that_cannot_be_written_is_a_clear_error(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    for bad in (blocker, blocker / "toc"):
        with pytest.raises(TocCacheError, match=f"TOC cache directory {bad} is not a writable directory"):
            prepare_toc_cache(bad)


def test_a_cache_dir_nobody_may_write_is_a_clear_error():
    # /proc/self is a directory that not even root can create files in (a permission bit would not stop root).
    with pytest.raises(TocCacheError, match="TOC cache directory /proc/self is not a writable directory"):
        prepare_toc_cache("/proc/self")


@pytest.mark.process
def test_scaffold_robot_refuses_an_unwritable_cache_in_one_line(tmp_path, spawn):
    fleet_file = tmp_path / "fleet.toml"
    fleet_file.write_text(fleet_toml(udp_ports(1)))
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    proc = spawn([PYTHON, "-m", "scaffold_agents.cli", "robot", "--fleet", str(fleet_file), "--id", "cf1",
                  "--toc-cache", str(blocker)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2
    last = err.strip().splitlines()[-1]
    assert last.startswith("scaffold robot: error: robot cf1: TOC cache directory")
    assert "--no-toc-cache" in last and "Traceback" not in err
