"""``scaffold bench record``: see :mod:`scaffold_agents.record.load`."""

from scaffold_agents.record.load import add_arguments, run  # noqa: F401
