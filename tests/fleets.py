"""Fleet files for tests: a shipped fleet with every port replaced by a free one."""

from __future__ import annotations

from pathlib import Path

from scaffold_agents.launch.localize import RESERVED_UDP, free_udp_ports, localize_file  # noqa: F401 (re-exported)

ROOT = Path(__file__).resolve().parents[1]


def localized_fleet(name: str, folder: Path, *, append: str = "", replace: dict[str, str] | None = None) -> Path:
    """deploy/<name>.toml with a free router port and free UDP ports, plus ``append``ed TOML."""
    return localize_file(ROOT / "deploy" / f"{name}.toml", folder / f"{name}.toml", append=append, replace=replace)
