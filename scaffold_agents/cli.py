"""The ``scaffold`` command: one entry point, one module per subcommand.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``. Modules are imported only when their command runs, so
``scaffold --help`` stays fast and a broken optional piece cannot break the rest.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from scaffold_agents.errors import UserError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("scaffold_agents.launch.demo_cmd", "run the paper's scenario (5 robots, 10 humans) on localhost"),
    "launch": ("scaffold_agents.launch.launch_cmd",
               "run any fleet on localhost, one OS process per robot, with delay injection"),
    "robot": ("scaffold_agents.robot.process",
              "run one robot process (real or simulated Crazyflie, chosen by its URI)"),
    "sim": ("scaffold_agents.sim.lab_cmd", "run the simulated lab: Crazyflies over CRTP/UDP, humans, mocap on Zenoh"),
    "router": ("scaffold_agents.launch.router", "run a zenoh router (the fleet's endpoint, TLS and access control)"),
    "mocap": ("scaffold_agents.mocap.bridge_cmd", "republish a real motion-capture system on Zenoh"),
    "teb": ("scaffold_agents.robot.teb_cmd",
            "compute (or load from cache) the tracking error bound and controller"),
    "record": ("scaffold_agents.record.record_cmd", "log every fleet message to an MCAP file"),
    "report": ("scaffold_agents.record.report_cmd", "turn a run's log into metrics.json and figures"),
    "bench": ("scaffold_agents.bench.bench_cmd", "run a benchmark and report its figures"),
    "command": ("scaffold_agents.operator.command_cmd",
                "send an operator command (takeoff, land, goto, estop) to a robot or all"),
    "console": ("scaffold_agents.console.console_cmd",
                "the operator's web console for a running fleet (localhost): see it, steer it"),
    "foxglove": ("scaffold_agents.console.foxglove_cmd",
                 "serve the fleet live to Foxglove (its WebSocket protocol, 3D scene)"),
    "check-config": ("scaffold_agents.runtime.check_config_cmd", "validate a fleet file and print a summary"),
    "keys": ("scaffold_agents.security.keys_cmd", "create the fleet's CA and certificates"),
}


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scaffold",
        description="SCAFFOLD multi-robot, multi-human collision avoidance over Zenoh.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, description=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0 if argv else 2
    name = argv[0]
    if name not in COMMANDS:
        parser.error(f"unknown command {name!r} (choose from {', '.join(COMMANDS)})")
    module_name, help_text = COMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f"scaffold: error: the {name!r} command is not available in this build", file=sys.stderr)
            return 2
        raise
    sub_parser = argparse.ArgumentParser(prog=f"scaffold {name}", description=help_text)
    module.add_arguments(sub_parser)
    args = sub_parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except UserError as exc:
        print(f"scaffold {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"scaffold {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
