"""``scaffold bench crowd``: the simulated crowd's own cost (:mod:`scaffold_agents.sim.crowd_bench`)."""

from scaffold_agents.sim.crowd_bench import add_arguments, run

__all__ = ["add_arguments", "run"]
