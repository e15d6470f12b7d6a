"""``scaffold bench mocap``: see :mod:`scaffold_agents.mocap.bench`."""

from scaffold_agents.mocap.bench import add_arguments, run  # noqa: F401
