"""``scaffold record``: log every message of a fleet to RUN_DIR/log.mcap until stopped.

Stops after ``--duration`` seconds, or cleanly on Ctrl-C / SIGTERM (the file
is then complete and indexed). Copies the fleet file to RUN_DIR/fleet.toml.
Prints one line when it is listening and a summary at the end (stderr);
``--json`` prints the summary as one JSON object on the last stdout line.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

from scaffold_agents.errors import UserError
from scaffold_agents.record.recorder import Recorder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Record every message on scaffold/<fleet>/** (and the robots' liveliness) with its receive time "
        "to RUN_DIR/log.mcap, an MCAP file that Foxglove and the mcap tools open. Stops after --duration, "
        "or cleanly on Ctrl-C/SIGTERM."
    )
    parser.add_argument("--fleet", required=True, metavar="FLEET.toml", help="the fleet file")
    parser.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder (created if missing)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: until Ctrl-C or SIGTERM)")
    parser.add_argument("--mode", choices=("peer", "client", "router"), default=None,
                        help="zenoh mode (default: the fleet file's)")
    parser.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                        help="zenoh endpoint to connect to, repeatable (default: the fleet file's)")
    parser.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                        help="zenoh endpoint to listen on, repeatable (default: the fleet file's)")
    parser.add_argument("--progress", type=float, default=10.0, metavar="S",
                        help="print a progress line every S seconds (0: never; default 10)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on the last stdout line")


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and args.duration <= 0:
        raise UserError("--duration must be positive")
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    recorder = Recorder(args.fleet, args.out, mode=args.mode, connect=args.connect, listen=args.listen)
    try:
        recorder.start()
        print(f"scaffold record: recording scaffold/{recorder.fleet.name}/** to {recorder.path}",
              file=sys.stderr, flush=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        next_progress = time.monotonic() + args.progress if args.progress > 0 else None
        while not stop.is_set() and recorder.error is None:
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            if next_progress is not None and now >= next_progress:
                print(f"scaffold record: {recorder.messages_written} messages so far", file=sys.stderr, flush=True)
                next_progress = now + args.progress
            waits = [0.5] + ([deadline - now] if deadline is not None else [])
            stop.wait(max(0.0, min(waits)))
    finally:
        summary = recorder.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    rejected = sum(summary.rejected.values())
    print(f"scaffold record: {summary.written} messages on {summary.channels} channels in "
          f"{summary.duration_s:.1f} s ({rejected} rejected, {summary.dropped} dropped), "
          f"CPU {100 * summary.cpu_fraction:.1f}% of one core -> {summary.path}", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps({
            "path": str(summary.path), "messages": summary.written, "channels": summary.channels,
            "dropped": summary.dropped, "rejected": summary.rejected, "duration_s": round(summary.duration_s, 3),
            "cpu_s": round(summary.cpu_s, 3), "cpu_fraction": round(summary.cpu_fraction, 4),
        }), flush=True)
    if recorder.error is not None:
        raise UserError(f"the recorder's writer failed: {recorder.error}")
    return 0
