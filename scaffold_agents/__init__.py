"""SCAFFOLD: scalable real-time multi-robot, multi-human collision avoidance.

Block diagram, as folders:

- ``robot/``       FaSTrack (tracking error bound, tracking controller), the planner,
                   and the robot process that wires them to the world.
- ``human_pred/``  confidence-aware Bayesian human prediction.
- ``runtime/``     the thin shell: config, wire format, keys, Zenoh transport.
- ``sim/``         the simulated lab (Crazyflies over CRTP/UDP, humans, mocap).
- ``bench/``       ``scaffold bench NAME --json``.
"""

__version__ = "0.1.0"
