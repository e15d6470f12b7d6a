"""Fleet files for tests: a shipped fleet with every port replaced by a free one."""

from __future__ import annotations

from pathlib import Path

from scaffold_agents.launch.localize import RESERVED_UDP, free_udp_ports, localize_file  # noqa: F401 (re-exported)

ROOT = Path(__file__).resolve().parents[1]

# The pair's crossing shortened (5 m each instead of 7.2; the robots still cross, the humans still walk
# through): the process tests fly it to keep the suite short.
PAIR_SHORTENED = {"goal = [7.0, 5.0, 0.0]": "goal = [5.0, 4.0, 0.0]",
                  "goal = [7.0, 1.0, 0.0]": "goal = [5.0, 2.0, 0.0]"}


def localized_fleet(name: str, folder: Path, *, append: str = "", replace: dict[str, str] | None = None) -> Path:
    """deploy/<name>.toml with a free router port and free UDP ports, plus ``append``ed TOML."""
    return localize_file(ROOT / "deploy" / f"{name}.toml", folder / f"{name}.toml", append=append, replace=replace)


def shortened_pair(folder: Path, *, append: str = "") -> Path:
    """The pair fleet on free ports with its crossing shortened (PAIR_SHORTENED)."""
    return localized_fleet("pair", folder, append=append, replace=PAIR_SHORTENED)
