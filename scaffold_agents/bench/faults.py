"""``scaffold bench faults``: a fault campaign against real processes (issue 18, item 2).

Each case is its own ``scaffold launch`` of a two-robot fleet (default: deploy/pair.toml
with every port made free): the router, the delay proxy where a case needs it, the
recorder, the simulated lab and one ``scaffold robot`` per drone over cflib. Once both
robots are airborne (and ``--settle`` seconds more), one fault is injected on the first
robot of the fleet, the *victim*; then the launch runs to its end and the case is scored
from what the run left behind, never from the injector's intent:

- ``contacts``: collisions of every kind in ground truth (metrics.json);
- ``survivors`` / ``survivors_at_goal``: robots whose process lived, and those of them
  that reached their goal in ground truth;
- ``peer_loss_detected_ms``: from the fault (the kill or SIGSTOP instant) to the time the
  survivor's peer table marked the victim lost (its log's "peer ... lost" line);
- ``victim_motors_off_ms``: from the fault (or, for ``estop_all``, the command's send time
  in the log) to the first ground-truth sample with the drone's motors off;
- ``recorder_dropped``: what the recorder says it dropped (metrics.json ``recorder``).

The fault injectors are :data:`INJECTORS`, one function per kind of fault; the bounds of
issue 18 are checked per case (``checks``, ``pass``). Last stdout line (``--json``): one
object with ``cases``, ``lease_ms``, ``bounds`` and ``pass``.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from scaffold_agents.errors import UserError
from scaffold_agents.launch.child import LaunchChild, processes_matching
from scaffold_agents.launch.localize import localize_text
from scaffold_agents.runtime import control
from scaffold_agents.runtime.config import Fleet, load_fleet, parse_fleet
from scaffold_agents.runtime.net import free_port

DEFAULT_FLEET = Path(__file__).resolve().parents[2] / "deploy" / "pair.toml"
PEER_LOSS_KILL_BOUND_MS = 100.0
LEASE_MARGIN_MS = 200.0
ESTOP_BOUND_MS = 100.0
COMMAND_SENDER = "faults"


@dataclass
class Context:
    """What an injector may act on: the running launch and the case's ports."""

    launch: LaunchChild
    fleet: Fleet
    fleet_path: Path
    victim: str
    lab_port: int | None = None
    link_port: int | None = None
    notes: list[str] = field(default_factory=list)
    # Called once the launch has ended (a garbage publisher to stop, say).
    after: list[Callable[[], None]] = field(default_factory=list)

    def robot_pid(self) -> int:
        return self.launch.pid_of("scaffold_agents.cli robot", f"--id {self.victim} ")


@dataclass(frozen=True)
class Case:
    name: str
    inject: Callable[[Context], float]  # returns the fault's instant (Unix s)
    summary: str
    peer_victim: bool = False  # the victim's peers must notice it is gone
    motors_off: bool = False  # the victim's motors must stop (watchdog or e-stop)
    lab_control: bool = False
    link_control: bool = False


# -- the injectors, one per kind of fault ------------------------------------------------

def kill_robot(ctx: Context) -> float:
    pid = ctx.robot_pid()
    t = time.time()
    os.kill(pid, signal.SIGKILL)
    ctx.notes.append(f"{ctx.victim} (pid {pid}) killed with SIGKILL")
    return t


def stop_robot(seconds: float) -> Callable[[Context], float]:
    def inject(ctx: Context) -> float:
        pid = ctx.robot_pid()
        t = time.time()
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(seconds)
        finally:
            os.kill(pid, signal.SIGCONT)  # whatever happens here, never leave a process stopped
        ctx.notes.append(f"{ctx.victim} (pid {pid}) stopped with SIGSTOP for {seconds:g} s, then SIGCONT")
        return t
    return inject


def router_restart(ctx: Context) -> float:
    pid = ctx.launch.pid_of("scaffold_agents.cli router ")
    t = time.time()
    os.kill(pid, signal.SIGKILL)
    line = ctx.launch.wait_line("router back", 30)
    ctx.notes.append(f"router (pid {pid}) killed with SIGKILL; the launcher said: {line.split('] ', 1)[-1]}")
    return t


def _port(port: int | None, what: str) -> int:
    if port is None:
        raise RuntimeError(f"{what} has no control port in this case's fleet")
    return port


def _order(ctx: Context, port: int | None, what: str, order: dict, note: str) -> float:
    """Send a fault order to a control port; the fault's time is the one its receiver reports."""
    reply = control.send(_port(port, what), order)
    ctx.notes.append(note)
    return float(reply["t"])


def mocap_dropout(seconds: float) -> Callable[[Context], float]:
    def inject(ctx: Context) -> float:
        return _order(ctx, ctx.lab_port, "the lab", {"op": "occlude", "body": ctx.victim, "for_s": seconds},
                      f"the lab's mocap did not see {ctx.victim} for {seconds:g} s")
    return inject


def link_loss(probability: float) -> Callable[[Context], float]:
    def inject(ctx: Context) -> float:
        return _order(ctx, ctx.lab_port, "the lab", {"op": "crtp_loss", "robot": ctx.victim, "p": probability},
                      f"{probability:.0%} of {ctx.victim}'s CRTP datagrams lost, both ways, to the end")
    return inject


def delay_spike(delay_ms: float, seconds: float) -> Callable[[Context], float]:
    def inject(ctx: Context) -> float:
        return _order(ctx, ctx.link_port, "the victim's link",
                      {"op": "delay", "delay_ms": delay_ms, "for_s": seconds},
                      f"{ctx.victim}'s zenoh link delayed {delay_ms:g} ms each way for {seconds:g} s")
    return inject


def garbage(ctx: Context) -> float:
    from scaffold_agents.bench.garbage import GarbagePublisher

    publisher = GarbagePublisher(ctx.fleet).start()
    t = time.time()

    def stop() -> None:
        sent = publisher.stop()
        by_kind = ", ".join(f"{k} {v}" for k, v in sorted(sent.items()))
        ctx.notes.append(f"garbage sent: {sum(sent.values())} payloads ({by_kind})")
    ctx.after.append(stop)
    return t


def estop_all(ctx: Context) -> float:
    t = time.time()
    done = subprocess.run(
        [sys.executable, "-m", "scaffold_agents.cli", "command", "--fleet", str(ctx.fleet_path), "all", "estop",
         "--sender", COMMAND_SENDER], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    if done.returncode != 0:
        raise UserError(f"scaffold command all estop failed:\n{done.stderr[-2000:]}")
    ctx.notes.append("scaffold command all estop (an operator process)")
    return t  # replaced by the command's own send time from the log when it is there


CASES: dict[str, Case] = {case.name: case for case in (
    Case("kill_robot", kill_robot, "the victim's process killed (SIGKILL) mid-flight", peer_victim=True,
         motors_off=True),
    Case("stop_robot_3s", stop_robot(3.0), "the victim's process frozen (SIGSTOP) 3 s, then SIGCONT",
         peer_victim=True, motors_off=True),
    Case("stop_robot_10s", stop_robot(10.0), "the victim's process frozen (SIGSTOP) 10 s, then SIGCONT",
         peer_victim=True, motors_off=True),
    Case("router_restart", router_restart, "the zenoh router killed (SIGKILL); the launcher restarts it"),
    Case("mocap_dropout_0.5s", mocap_dropout(0.5), "the mocap does not see the victim for 0.5 s", lab_control=True),
    Case("mocap_dropout_3s", mocap_dropout(3.0), "the mocap does not see the victim for 3 s", lab_control=True),
    Case("link_loss_10pct", link_loss(0.1), "10 % of the victim's CRTP datagrams lost", lab_control=True),
    Case("delay_spike_300ms", delay_spike(300.0, 5.0), "the victim's zenoh link 300 ms late each way for 5 s",
         link_control=True),
    Case("garbage", garbage, "malformed messages on every key of the fleet, from the first airborne to the end"),
    Case("estop_all", estop_all, "scaffold command all estop", motors_off=True),
)}
INJECTORS = {name: case.inject for name, case in CASES.items()}


def parse_cases(text: str | None) -> list[Case]:
    """``a,b,...`` -> the cases in that order (every case when None); UserError on a bad name."""
    if text is None:
        return list(CASES.values())
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in CASES]
    if unknown or not names:
        raise UserError(f"--cases {text!r}: unknown case {', '.join(unknown) or '(none given)'}; "
                        f"the cases are {', '.join(CASES)}")
    if len(set(names)) != len(names):
        raise UserError(f"--cases {text!r}: a case is named twice")
    return [CASES[n] for n in names]


# -- measurements, from the run's logs and ground truth --------------------------------------

LOSS_LINE = re.compile(r"peer (\S+) lost \(liveliness\) at (\d+(?:\.\d+)?)")


def peer_loss_ms(log_text: str, victim: str, fault_t: float) -> float | None:
    """Milliseconds from ``fault_t`` to the first "peer VICTIM lost" line at or after it, or None."""
    times = [float(t) for who, t in LOSS_LINE.findall(log_text) if who == victim and float(t) >= fault_t]
    return round((min(times) - fault_t) * 1e3, 1) if times else None


def motors_off_ms(t, motors_on, fault_t: float) -> float | None:
    """Milliseconds from ``fault_t`` to the first ground-truth sample (times ``t``) with the motors off."""
    for time_s, on in zip(t, motors_on):
        if time_s >= fault_t and not on:
            return round((float(time_s) - fault_t) * 1e3, 1)
    return None


def command_sent_at(run_dir: Path, fleet: Fleet) -> float | None:
    """The send time (its own ``t``) of the first ``all estop`` of this campaign in the run's log."""
    import json

    from scaffold_agents.record.mcap_log import LOG_NAME, read_log
    from scaffold_agents.runtime import keys

    topic = keys.command(fleet.name, keys.ALL, COMMAND_SENDER)
    for record in read_log(run_dir / LOG_NAME, topics=[topic]):
        return float(json.loads(record.data)["t"])
    return None


def modes_after(times: list[float], modes: list[str], fault_t: float) -> list[str]:
    """The robot's modes from the last one before ``fault_t`` on, repeats removed."""
    out: list[str] = []
    for k, (t, mode) in enumerate(zip(times, modes)):
        if t < fault_t and k + 1 < len(times) and times[k + 1] < fault_t:
            continue
        if not out or out[-1] != mode:
            out.append(mode)
    return out


# A planning cycle the worker answered too late: the robot held its plan (rule 5), a sign of a
# starved machine rather than of the fault's handling, so counted apart (the CI's loaded run saw
# one under garbage).
LATE_PLANNING = "planning cycle failed: the planning worker did not answer"


def log_problems(logs: Path) -> tuple[dict[str, int], dict[str, int]]:
    """Per process log: tracebacks and ERROR lines (what went wrong inside the processes), and
    apart from them the planning cycles the worker answered too late."""
    problems, late = {}, {}
    for path in sorted(logs.glob("*.log")):
        text = path.read_text(errors="replace")
        n_late = text.count(LATE_PLANNING)
        count = text.count("Traceback") + len(re.findall(r" ERROR[: ]", text)) - n_late
        if count:
            problems[path.stem] = count
        if n_late:
            late[path.stem] = n_late
    return problems, late


def checks(case: Case, result: dict, lease_ms: float) -> dict[str, bool]:
    """Issue 18's bounds for this case (docs/results.md, "Faults")."""
    out = {"no_contact": result["contacts"] == 0, "recorder_dropped_0": result["recorder_dropped"] == 0}
    loss = result.get("peer_loss_detected_ms")
    if case.name == "kill_robot":
        out["survivors_at_goal"] = bool(result["survivors"]) and result["survivors_at_goal"] == result["survivors"]
        out["peer_loss_within_100ms"] = loss is not None and loss <= PEER_LOSS_KILL_BOUND_MS
    elif case.name.startswith("stop_robot"):
        out["peer_loss_within_lease_plus_200ms"] = loss is not None and loss <= lease_ms + LEASE_MARGIN_MS
    elif case.name == "garbage":  # the robots reject, count and fly on to their goals
        out["survivors_at_goal"] = result["survivors_at_goal"] == result["survivors"] == [*result["rejected_by_robot"]]
        out["rejected_and_counted"] = all(n > 0 for n in result["rejected_by_robot"].values())
    elif case.name == "estop_all":
        off = result.get("victim_motors_off_ms")
        out["motors_off_within_100ms"] = off is not None and off <= ESTOP_BOUND_MS
    return out


def _contacts(metrics: dict) -> int | None:
    collisions = metrics.get("collisions") or {}
    if not collisions or any(v is None for v in collisions.values()):
        return None
    return int(sum(collisions.values()))


def _motors(run, robot_id: str) -> tuple[Any, Any]:
    truth = run.truth
    if truth is None or robot_id not in truth.ids:
        return [], []
    column = truth.ids.index(robot_id)
    return truth.t, truth.motors_on[:, column]


def score_case(case: Case, ctx: Context, fault_t: float, metrics: dict, run_dir: Path) -> dict:
    """One case's row of the campaign (see the module docstring for what each field means)."""
    from scaffold_agents.record.run_data import load_run

    run = load_run(run_dir)
    robots = [r.id for r in ctx.fleet.robots]
    died = set((metrics.get("launch") or {}).get("robots_died", []))
    survivors = [rid for rid in robots if rid not in died]
    per_robot = metrics.get("per_robot", {})
    result: dict = {
        "victim": ctx.victim if case.name not in ("router_restart", "garbage", "estop_all") else None,
        "fault_t": round(fault_t, 3),
        "outcome": metrics.get("outcome"),
        "contacts": _contacts(metrics),
        "collisions": metrics.get("collisions"),
        "survivors": survivors,
        "survivors_at_goal": [rid for rid in survivors if per_robot.get(rid, {}).get("at_goal")],
        "min_sep_robot_robot_m": metrics.get("min_sep_robot_robot_m"),
        "min_sep_robot_human_m": metrics.get("min_sep_robot_human_m"),
        "recorder_dropped": (metrics.get("recorder") or {}).get("dropped"),
    }
    if case.peer_victim:
        detected = {rid: peer_loss_ms(_read(run_dir / "logs" / f"robot-{rid}.log"), ctx.victim, fault_t)
                    for rid in robots if rid != ctx.victim}
        known = [v for v in detected.values() if v is not None]
        result["peer_loss_detected_ms"] = max(known) if known and len(known) == len(detected) else None
        result["peer_loss_detected_ms_by_robot"] = detected
    if case.motors_off:
        victims = robots if case.name == "estop_all" else [ctx.victim]
        off = {rid: motors_off_ms(*_motors(run, rid), fault_t) for rid in victims}
        known_off = [v for v in off.values() if v is not None]
        result["victim_motors_off_ms"] = max(known_off) if len(known_off) == len(off) else None
        result["motors_off_ms_by_robot"] = off
    result["modes_after_fault"] = {rid: modes_after(run.statuses[rid].t, run.statuses[rid].mode, fault_t)
                                   for rid in robots if rid in run.statuses}
    result["rejected_by_robot"] = {rid: sum((per_robot.get(rid, {}).get("rejected") or {}).values())
                                   for rid in robots}
    result["rejected_by_recorder"] = sum((metrics.get("rejected_messages") or {}).values())
    result["teb_violations"] = metrics.get("teb_violations")
    # The victim's own are expected where its drone falls or flies blind: apart, per robot.
    result["teb_violations_by_robot"] = {rid: per_robot.get(rid, {}).get("teb_violations") for rid in robots}
    result["log_problems"], result["late_planning_cycles"] = log_problems(run_dir / "logs")
    return result


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


# -- one case: its own launch ----------------------------------------------------------------

def case_fleet(source: Path, folder: Path, case: Case) -> tuple[Path, int | None, int | None]:
    """The case's fleet file: ``source`` with free ports, and the control ports the case needs."""
    text = localize_text(source.read_text())
    lab_port = link_port = None
    if case.lab_control:
        lab_port = free_port(socket.SOCK_DGRAM)
        if re.search(r"^\[sim\]\s*$", text, re.MULTILINE):
            text = re.sub(r"^\[sim\]\s*$", f"[sim]\ncontrol_port = {lab_port}", text, count=1, flags=re.MULTILINE)
        else:
            text += f"\n[sim]\ncontrol_port = {lab_port}\n"
    if case.link_control:
        link_port = free_port(socket.SOCK_DGRAM)
        victim = parse_fleet(text, str(source)).robots[0].id
        text += f'\n[[links]]\nrobot = "{victim}"\ncontrol_port = {link_port}\n'
    path = folder / "fleet.toml"
    path.write_text(text)
    return path, lab_port, link_port


def _say(text: str) -> None:
    print(f"bench faults: {text}", file=sys.stderr, flush=True)


def _wait_airborne(launch: LaunchChild, fleet: Fleet, first_timeout_s: float) -> None:
    for k, robot in enumerate(fleet.robots):
        launch.wait_line(f"{robot.id} airborne", first_timeout_s if k == 0 else 60)


def _clean_leftovers(folder: Path, notes: list[str]) -> None:
    """Nothing of the case may outlive it: SIGKILL by PID whatever still names its folder."""
    left = processes_matching(str(folder))
    for pid, cmdline in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        notes.append(f"left behind and killed: pid {pid} {cmdline[:120]}")


def run_case(case: Case, source: Path, out: Path, timeout_s: float, settle_s: float) -> dict:
    """Launch, wait until both robots fly, inject, let the launch end, score."""
    folder = out / case.name
    folder.mkdir(parents=True, exist_ok=True)
    fleet_path, lab_port, link_port = case_fleet(source, folder, case)
    fleet = load_fleet(fleet_path)
    launch = LaunchChild(fleet_path, folder / "run", timeout_s)
    ctx = Context(launch, fleet, fleet_path, fleet.robots[0].id, lab_port, link_port)
    fault_t = None
    try:
        _wait_airborne(launch, fleet, 600)
        time.sleep(settle_s)
        _say(f"{case.name}: {case.summary}")
        fault_t = case.inject(ctx)
        metrics = launch.result(timeout_s + 120)
    except (AssertionError, control.ControlError, subprocess.TimeoutExpired) as exc:
        ctx.notes.append(f"the case could not run to its end: {str(exc).splitlines()[0]}")
        metrics = None
    finally:
        launch.close()
        for after in ctx.after:
            after()
        (folder / "launch.log").write_text("\n".join(launch.lines) + "\n")  # the launcher's progress lines
        _clean_leftovers(folder, ctx.notes)
    if metrics is None or fault_t is None or not (folder / "run" / "log.mcap").exists():
        return {"error": True, "notes": ctx.notes + launch.lines[-10:], "run_dir": str(folder / "run")}
    if case.name == "estop_all":
        fault_t = command_sent_at(folder / "run", fleet) or fault_t
    result = score_case(case, ctx, fault_t, metrics, folder / "run")
    result["notes"] = ctx.notes + (metrics.get("notes") or [])
    result["run_dir"] = str(folder / "run")
    return result


# -- the command line ------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cases", metavar="A,B,...",
                        help=f"the cases to run, in order (default all: {', '.join(CASES)})")
    parser.add_argument("--out", type=Path, metavar="DIR", help="one run folder per case under DIR "
                        "(default runs/<time>-faults)")
    parser.add_argument("--fleet", type=Path, default=DEFAULT_FLEET,
                        help="a fleet of two or more robots on localhost (default deploy/pair.toml); its ports "
                             "are replaced by free ones, its first robot is the victim")
    parser.add_argument("--timeout", type=float, default=120.0, metavar="S",
                        help="each launch's mission timeout (default 120 s)")
    parser.add_argument("--settle", type=float, default=4.0, metavar="S",
                        help="seconds between both robots airborne and the fault (default 4: past the "
                             "take-off, in cruise)")


def _check(args: argparse.Namespace) -> list[Case]:
    cases = parse_cases(args.cases)
    if not args.fleet.exists():
        raise UserError(f"--fleet {args.fleet}: no such file")
    if len(load_fleet(args.fleet).robots) < 2:
        raise UserError(f"--fleet {args.fleet}: the campaign needs at least two robots (a victim and a survivor)")
    for name in ("timeout", "settle"):
        if not getattr(args, name) >= 0:
            raise UserError(f"--{name} must be a non-negative number of seconds")
    return cases


def run(args: argparse.Namespace) -> dict:
    from datetime import datetime

    cases = _check(args)
    fleet = load_fleet(args.fleet)
    out = args.out or Path("runs") / f"{datetime.now():%Y%m%d-%H%M%S}-faults"
    out.mkdir(parents=True, exist_ok=True)
    lease_ms = float(fleet.zenoh.lease_ms)
    started, load = time.monotonic(), os.getloadavg()
    results: dict[str, dict] = {}
    for case in cases:
        _say(f"case {case.name} ({len(results) + 1} of {len(cases)}), run folder {out / case.name}")
        result = run_case(case, args.fleet, out, args.timeout, args.settle)
        if not result.get("error"):
            result["checks"] = checks(case, result, lease_ms)
            result["pass"] = all(result["checks"].values())
        else:
            result["pass"] = False
        results[case.name] = result
        _say(f"{case.name}: {'pass' if result['pass'] else 'FAIL'} {result.get('checks', result.get('notes'))}")
    return {
        "fleet": args.fleet.name,
        "robots": [r.id for r in fleet.robots],
        "lease_ms": lease_ms,
        "peer_timeout_s": fleet.timing.peer_timeout_s,
        "bounds": {"peer_loss_kill_ms": PEER_LOSS_KILL_BOUND_MS,
                   "peer_loss_sigstop_ms": lease_ms + LEASE_MARGIN_MS, "estop_motors_off_ms": ESTOP_BOUND_MS,
                   "contacts": 0, "recorder_dropped": 0},
        "cases": results,
        "pass": all(r["pass"] for r in results.values()),
        "out": str(out),
        "wall_s": round(time.monotonic() - started, 1),
        "machine": {"cpus": os.cpu_count(), "load_avg_at_start": [round(v, 2) for v in load]},
    }
