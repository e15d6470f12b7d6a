"""``scaffold demo``: the paper's scenario (deploy/paper.toml) on localhost, to completion."""

from __future__ import annotations

import argparse
from pathlib import Path

from scaffold_agents.errors import UserError
from scaffold_agents.launch import launch_cmd

PAPER = Path(__file__).resolve().parents[2] / "deploy" / "paper.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", type=Path, default=PAPER, help=f"fleet file (default {PAPER.name})")
    launch_cmd.add_common(parser)


def run(args: argparse.Namespace) -> int:
    if not args.fleet.exists():
        raise UserError(f"fleet file {args.fleet} not found (the demo runs from a checkout of the repository)")
    return launch_cmd.run(args)
