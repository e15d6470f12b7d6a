"""A small fleet for the mocap tests: two robots, one human, peer-to-peer zenoh."""


def fleet_text(name: str = "lab", rate_hz: float = 100.0, latency_s: float = 0.004) -> str:
    return f"""
name = "{name}"

[arena]
min = [0.0, 0.0, 0.0]
max = [8.0, 6.0, 2.5]

[[robots]]
id = "cf1"
priority = 0
uri = "udp://127.0.0.1:19850"
start = [1.0, 1.0, 0.0]
goal = [7.0, 5.0, 0.0]

[[robots]]
id = "cf2"
priority = 1
uri = "udp://127.0.0.1:19851"
start = [1.0, 5.0, 0.25]
goal = [7.0, 1.0, 0.0]

[[humans]]
id = "h1"
start = [4.0, 0.4]
goals = [[4.0, 5.6]]

[zenoh]
mode = "peer"

[mocap]
rate_hz = {rate_hz}
latency_s = {latency_s}
"""
