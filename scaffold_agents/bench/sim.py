"""``scaffold bench sim``: see :mod:`scaffold_agents.sim.bench`."""

from scaffold_agents.sim.bench import add_arguments, run  # noqa: F401
