"""``windhover launch``: the whole stack in one command (docs/launch.md).

    windhover launch [--scenario lab] [--no-console] [--out DIR] [ports ...]
    windhover launch --headless --scenario NAME [--clock lockstep] [--airframe A] [--controller C]
                     [--feedforward off|trim|inversion] [--compare ff|adapt|nominal] [--workers K] [--json]
                     [--out DIR]

Interactive (the main job): ``windhover sitl`` (the default lab, real time),
``windhover autopilot`` and the console (``windhover gcs``) as children of one
:class:`windhover.supervisor.Supervisor`; the autopilot's ground-station link
goes through a :class:`windhover.mavlink_router.GcsRouter`, which serves the
console and copies everything to the standard ground-station port (UDP
127.0.0.1:14550, where QGroundControl and ``mavproxy.py --master
udpin:127.0.0.1:14550`` listen), so an external station can fly alongside the
console. Quitting the console, Ctrl-C twice, SIGTERM, or the exit of the
simulator or the autopilot stops every child and frees every port (children
also get PDEATHSIG, so even a SIGKILL of the launcher leaves no orphan). A
console that *dies* (a signal, a crash) does not end the flight: the launcher
says so on stderr with the command that attaches a new console
(:func:`attach_command`), and the autopilot's ground-station failsafe
(``FS_GCS_*``) acts as configured meanwhile.

Headless: the scenario is flown without the console and the run ends with
the simulator (the scenario's duration or ``--duration``); the report
(windhover/stack_experiments.py) is computed from the simulator's run log and
the autopilot's tick log. A scenario that starts in the air is taken over in
HOLD at its initial position (``windhover autopilot --start-hold``); one that
starts on the floor is armed and taken off by the autopilot itself as soon as
its pre-arm checks pass (``windhover autopilot --takeoff H``), so a lockstep
run stays deterministic. ``--script`` adds ground-station commands (timed on
the wall clock). The cases of a lockstep ``--compare`` fly at once, ``--workers`` stacks at a time, each
on its own ports (:func:`fly_headless_cases`): a lockstep flight is the same to the last bit however the
machine schedules it, and one stack keeps only about half a core busy (its processes wait for each other).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import math
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sitl.config import ConfigError
from windhover.supervisor import Child, Outcome, Supervisor, python_module
from windlink.frames import vec3
from windlink.vocabulary import GCS_PORT, RC_PORT, Feedforward, check_speed

DEFAULT_SCENARIO = "lab"
DEFAULT_GCS_PORT = GCS_PORT
DEFAULT_RC_PORT = RC_PORT
DEFAULT_TAKEOFF_M = 1.0
FEEDFORWARDS = {f.label: int(f) for f in Feedforward}   # CTL_FF values (docs/parameters.md)
INFO_FILE = "launch.json"
DOUBLE_CTRL_C_S = 2.0
EXIT_CHILD_FAILED = 1


class LaunchError(RuntimeError):
    """The stack did not run to its end (a child failed, timed out, or the helicopter crashed)."""


# --------------------------------------------------------------------------- arguments

def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port {text!r} is not an integer") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"port {v} outside the allowed range [0, 65535] (0 = pick a free one)")
    return v


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--headless", action="store_true",
                   help="fly the scenario without the console and exit with its report")
    p.add_argument("--scenario", default=None,
                   help=f"scenario name (sitl/scenarios) or TOML file (default {DEFAULT_SCENARIO}; required headless)")
    p.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime",
                   help="realtime (default) or lockstep (deterministic, as fast as the autopilot answers)")
    p.add_argument("--speed", type=float, default=1.0, metavar="N",
                   help="realtime: simulation at N times the wall clock (0.1 to 20; passed to the simulator and "
                        "the autopilot; docs/faults.md)")
    p.add_argument("--airframe", default="", help="airframe name or TOML file (default: the scenario's)")
    p.add_argument("--controller", default=None, help="feedback controller of the autopilot (CTL_FB name)")
    p.add_argument("--feedforward", default=None, choices=sorted(FEEDFORWARDS),
                   help="feedforward of the autopilot (CTL_FF; default: the autopilot's)")
    p.add_argument("--compare", default=None, choices=("ff", "adapt", "nominal"),
                   help="headless: fly each case of the experiment (ff: without and with feedforward; "
                        "adapt: paper-f's adaptation off / on and the PID on direct mode's perturbed "
                        "plant of --seed; nominal: the same on the airframe file's plant)")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="headless --compare: stacks flying at once (default: lockstep, one per case up to twice "
                        "the CPU count; realtime, 1: its timing is the subject); concurrent cases get their own "
                        "free ports and no external ground-station output")
    p.add_argument("--seed", type=int, default=0, help="seed of every random source (default 0)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated seconds (default: the scenario's)")
    p.add_argument("--takeoff", type=float, default=DEFAULT_TAKEOFF_M, metavar="H",
                   help=f"headless, scenario on the floor: the autopilot arms and takes off to H m "
                        f"(default {DEFAULT_TAKEOFF_M:g})")
    p.add_argument("--script", default=None, metavar='"CMD; CMD"',
                   help="headless: also run these ground-station commands (windhover gcs -c; wall-clock timed)")
    p.add_argument("--view", nargs="?", const="native", default=None, choices=("native", "web"),
                   help="also start the live 3-D view (windhover view, read only; --view web: the browser viewer "
                        "on 127.0.0.1, its address printed; docs/view.md); it never stops the stack")
    p.add_argument("--no-mcap", action="store_true",
                   help="do not write DIR/flight.mcap at the end (docs/logs.md; `windhover log DIR --mcap` "
                        "converts later)")
    p.add_argument("--no-console", action="store_true",
                   help="interactive: no console, only the external ground station (Ctrl-C stops)")
    p.add_argument("--zenoh-port", type=_port, default=None,
                   help="Zenoh on tcp/127.0.0.1:P (0 = a free port) instead of the default, the Unix socket in "
                        "the per-user run directory (docs/protocols.md)")
    p.add_argument("--rc-port", type=_port, default=DEFAULT_RC_PORT,
                   help=f"RC link udp port of the simulated receiver (default {DEFAULT_RC_PORT}; 0 = free port)")
    p.add_argument("--gcs-port", type=_port, default=DEFAULT_GCS_PORT,
                   help=f"udp port an external ground station listens on (default {DEFAULT_GCS_PORT}; 0 = none)")
    p.add_argument("--signing-key", default=None, metavar="FILE", help="MAVLink 2 signing key for every link")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run directory: logs, launch.json, report.json (default runs/launch-SCENARIO-<time>)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="headless: wall-clock limit per flight (default: generous, from the duration)")
    p.add_argument("--json", action="store_true", help="headless: print exactly one JSON object (the report)")


# --------------------------------------------------------------------------- stack description

@dataclass(frozen=True)
class Ports:
    zenoh: int | None   # None: the run directory's Unix socket (windlink.zenoh_config.default_endpoint)
    rc: int
    gcs: int      # 0: no external ground-station output


@dataclass(frozen=True)
class StackSpec:
    """Everything needed to start one stack (one flight in headless mode)."""

    scenario: str
    airframe: str
    clock: str
    seed: int
    ports: Ports
    run_dir: Path
    duration: float | None = None
    controller: str | None = None
    params: dict[str, float] = field(default_factory=dict)
    start_hold: tuple[float, float, float] | None = None
    takeoff: float | None = None       # unattended takeoff (headless, scenario on the floor)
    script: str | None = None          # ground-station script run alongside (headless)
    console: bool = False
    signing_key: str | None = None
    log: bool = True
    autopilot_args: tuple[str, ...] = ()   # extra argv of the autopilot (an experiment's --wind-map, ...)
    mcap: bool = True                      # write run_dir/flight.mcap at the end (with log)
    view: str | None = None                # --view: the live view beside the stack (windhover/view/with_stack.py)
    speed: float = 1.0                     # realtime: simulation time / wall time (sitl and autopilot --speed)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port the kernel says is free now (tiny race until the child binds it; loopback only)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def resolve_ports(zenoh: int | None, rc: int, gcs: int) -> Ports:
    z = None if zenoh is None else zenoh or free_port(socket.SOCK_STREAM)
    return Ports(z, rc or free_port(socket.SOCK_DGRAM), gcs)


def case_ports(n: int) -> list[Ports]:
    """``n`` sets of free loopback ports for stacks that fly at once (a Zenoh TCP port and an RC UDP port each,
    no external ground-station output): every socket is held until all are chosen, so no two stacks get
    the same port (the race until a child binds its port is :func:`free_port`'s)."""
    held: list[socket.socket] = []
    try:
        out = []
        for _ in range(n):
            z, rc = socket.socket(socket.AF_INET, socket.SOCK_STREAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            held += [z, rc]
            z.bind(("127.0.0.1", 0))
            rc.bind(("127.0.0.1", 0))
            out.append(Ports(z.getsockname()[1], rc.getsockname()[1], 0))
        return out
    finally:
        for sock in held:
            sock.close()


def zenoh_endpoint(ports: Ports) -> str:
    """Where the stack's lab listens (every child authenticates from the same run directory)."""
    from windlink import zenoh_config as zc
    from windlink.run_dir import default_run_dir

    return zc.default_endpoint(default_run_dir()) if ports.zenoh is None else zc.tcp_endpoint(ports.zenoh)


def _zenoh_files(d: Path, port: int) -> tuple[Path, Path]:
    ep = f"tcp/127.0.0.1:{port}"
    lab, client = d / "zenoh-lab.json5", d / "zenoh-client.json5"
    lab.write_text(json.dumps({"listen": {"endpoints": [ep]}}) + "\n")
    # Clients keep retrying, so the start order of the processes does not matter.
    client.write_text(json.dumps({"connect": {"endpoints": [ep], "timeout_ms": -1, "exit_on_failure": False}}) + "\n")
    return lab, client


def children(spec: StackSpec, router_vehicle_port: int, console_port: int | None) -> list[Child]:
    """argv of the simulator, the autopilot and the ground station for ``spec``."""
    d = spec.run_dir
    d.mkdir(parents=True, exist_ok=True)
    zlab: list[str] = []      # none: the children's defaults meet on the run directory's Unix socket
    zclient: list[str] = []
    if spec.ports.zenoh is not None:
        lab_file, client_file = _zenoh_files(d, spec.ports.zenoh)
        zlab, zclient = ["--zenoh-config", str(lab_file)], ["--zenoh-config", str(client_file)]
    key = ["--signing-key", spec.signing_key] if spec.signing_key else []
    sitl = ["sitl", "--scenario", spec.scenario, "--clock", spec.clock, "--rc", f"udpin:127.0.0.1:{spec.ports.rc}",
            *zlab, "--seed", str(spec.seed), *key]
    if spec.airframe:
        sitl += ["--airframe", spec.airframe]
    if spec.duration is not None:
        sitl += ["--duration", repr(spec.duration)]
    speed = ["--speed", repr(spec.speed)] if spec.speed != 1.0 else []
    sitl += speed
    if spec.log:
        sitl += ["--log", str(d / "sitl")]
    ap = ["autopilot", "--airframe", spec.airframe,
          "--rc", f"udpout:127.0.0.1:{spec.ports.rc}", *zclient,
          "--gcs", f"udpout:127.0.0.1:{router_vehicle_port}", *key, *speed]
    if spec.controller:
        ap += ["--controller", spec.controller]
    if spec.params:
        pf = d / "autopilot-params.toml"
        pf.write_text("".join(f"{k} = {v!r}\n" for k, v in sorted(spec.params.items())))
        ap += ["--params", str(pf)]
    if spec.start_hold is not None:
        ap += [f"--start-hold={','.join(repr(float(v)) for v in spec.start_hold)}"]
    if spec.takeoff is not None:
        ap += ["--takeoff", repr(spec.takeoff)]
    if spec.log:
        ap += ["--log", str(d / "autopilot")]
    ap += list(spec.autopilot_args)
    out = [Child("sitl", python_module("windhover", *sitl), log_path=str(d / "sitl.log")),
           Child("autopilot", python_module("windhover", *ap), log_path=str(d / "autopilot.log"))]
    if console_port is not None:
        gcs = ["gcs", "--connect", f"udpout:127.0.0.1:{console_port}", *zclient, *key]
        if spec.console:
            # Detachable: "quit" ends the run, a dead console leaves the flight to the failsafe.
            out.append(Child("console", python_module("windhover", *gcs), interactive=True, detachable=True))
        elif spec.script is not None:
            gcs += ["--timeout", "30", "-c", spec.script]
            out.append(Child("gcs-script", python_module("windhover", *gcs), log_path=str(d / "gcs.log"),
                             required=False))
    return out


def attach_command(spec: StackSpec, console_port: int) -> str:
    """The command line that attaches a console to a running stack's router (one console at a time: the
    router answers the last station that sent to this port; another station joins on --gcs-port)."""
    cmd = ["windhover", "gcs", "--connect", f"udpout:127.0.0.1:{console_port}"]
    if spec.ports.zenoh is not None:
        cmd += ["--zenoh-config", str(spec.run_dir / "zenoh-client.json5")]
    if spec.signing_key:
        cmd += ["--signing-key", spec.signing_key]
    return " ".join(cmd)


def _router(spec: StackSpec, want_console: bool) -> Any:
    from windhover.mavlink_router import Endpoint, GcsRouter
    from windlink.mavlink_link import LinkError, load_signing_key

    try:
        key = load_signing_key(spec.signing_key) if spec.signing_key else None
    except LinkError as exc:
        raise ConfigError("--signing-key", "signing key", str(exc)) from None
    eps = []
    if want_console:
        eps.append(Endpoint("console", "in", 0))
    if spec.view:   # the live view hears the telemetry on its own port (it never sends)
        eps.append(Endpoint("viewer", "out", free_port(socket.SOCK_DGRAM)))
    if spec.ports.gcs:
        eps.append(Endpoint("external", "out", spec.ports.gcs))
    return GcsRouter(eps, key=key)   # with a key it forwards verified frames only (docs/launch.md)


def write_info(spec: StackSpec, sup: Supervisor, router: Any) -> Path:
    """``launch.json``: pids and ports of this stack (for tools and tests)."""
    console_udp = next((e.port for e in router.endpoints if e.name == "console"), None)
    info = {"pid": os.getpid(), "children": sup.pids(), "scenario": spec.scenario, "clock": spec.clock,
            "zenoh_endpoint": zenoh_endpoint(spec.ports),
            "ports": {"zenoh_tcp": spec.ports.zenoh, "rc_udp": spec.ports.rc,
                      "gcs_external_udp": spec.ports.gcs or None,
                      "router_vehicle_udp": router.vehicle_port,
                      "console_udp": console_udp},
            "console_attach": attach_command(spec, console_udp) if console_udp is not None else None,
            "run_dir": str(spec.run_dir)}
    p = spec.run_dir / INFO_FILE
    tmp = p.with_suffix(".tmp")
    tmp.write_text(json.dumps(info, indent=1) + "\n")
    os.replace(tmp, p)
    return p


@contextlib.contextmanager
def _signals(handler: Any, sigs: tuple[int, ...]) -> Iterator[None]:
    old = {s: signal.signal(s, handler) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _tail(path: Path, n: int = 15) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(f"    {ln}" for ln in lines[-n:])


def write_flight_mcap(run_dir: Path, quiet: bool = False, stop_reason: str = "") -> None:
    """``DIR/flight.mcap`` (windhover/mcap_log.py, docs/logs.md) from the logs of the flight that just ended,
    however it ended (a crash, a killed child); a failure is said on stderr, never raised: the flight and its
    own logs stand without it."""
    from windhover import mcap_log

    if stop_reason.startswith("signal"):
        # Stopped by a signal: the launcher ends within its grace period (docs/launch.md, "Signals"), which a
        # long flight's conversion would not keep; the logs are whole, the file can be written later.
        print(f"windhover launch: {run_dir / mcap_log.FLIGHT_FILE} not written (stopped by {stop_reason}); "
              f"windhover log {run_dir} --mcap writes it", file=sys.stderr, flush=True)
        return
    if not (run_dir / mcap_log.SITL_DIR / "meta.json").is_file():
        return   # the simulator never started its log: nothing to convert (the launch error says why)
    out = run_dir / mcap_log.FLIGHT_FILE
    if not quiet:   # a long flight takes a while (docs/logs.md): say what is going on first
        print(f"windhover launch: writing {out} ...", end="", file=sys.stderr, flush=True)
    try:
        s = mcap_log.write_flight_mcap(run_dir, out)
    except Exception as exc:   # after the flight nothing may take its logs down: said, not hidden
        lead = "" if quiet else "\n"
        why = str(exc) if isinstance(exc, (ValueError, OSError)) else f"{type(exc).__name__}: {exc}"
        print(f"{lead}windhover launch: {out} not written: {why}", file=sys.stderr, flush=True)
        return
    if not quiet:
        print(f" {sum(s.counts.values())} ROS 2 messages", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- headless

@dataclass(frozen=True)
class FlightRun:
    """One headless flight through the processes: where its logs are and how it ended."""

    spec: StackSpec
    outcome: Outcome | None     # None: flown in direct mode (windhover/direct.py)
    wall_s: float
    info: dict[str, Any]


class _Stops:
    """The supervisors of the stacks flying now: a stop request (a signal, another case's failure) reaches
    each of them once, and a stack that starts after it is stopped at once; a second signal ends every
    child at once (:meth:`Supervisor.escalate`), as for one stack."""

    def __init__(self) -> None:
        self._lock = threading.RLock()   # re-entrant: the signal handler runs in the main thread, which may hold it
        self._sups: list[Supervisor] = []
        self.reason: str | None = None

    def add(self, sup: Supervisor) -> None:
        with self._lock:
            self._sups.append(sup)
            if self.reason is not None:
                sup.request_stop(self.reason)

    def stop(self, reason: str) -> None:
        """Stop every stack (nothing more if they are being stopped already)."""
        with self._lock:
            if self.reason is None:
                self.reason = reason
                for sup in self._sups:
                    sup.request_stop(reason)

    def on_signal(self, signum: int, frame: Any) -> None:
        with self._lock:
            if self.reason is None:
                self.stop(f"signal {signal.Signals(signum).name}")
            else:
                for sup in self._sups:
                    sup.escalate()


_HEADLESS_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def fly_headless(spec: StackSpec, timeout_s: float, quiet: bool = False) -> FlightRun:
    """Run one stack until the simulator ends the scenario; raise LaunchError otherwise."""
    stops = _Stops()
    with _signals(stops.on_signal, _HEADLESS_SIGNALS):
        return _fly_stack(spec, timeout_s, quiet, stops)


def default_workers(clock: str, cases: int) -> int:
    """Stacks flying at once by default: lockstep, one per case up to twice the CPU count (a lockstep stack
    flies the same to the last bit however it is scheduled, and keeps only about half a core busy: its two
    processes wait for each other over the wire; measured on a 2-core machine, paper-e-crosswind's three
    cases took 0.55 of their wall time in CPU one after the other); real time, one (its timing is the
    subject, and stacks sharing the cores would be late)."""
    return max(1, min(cases, 2 * (os.cpu_count() or 1))) if clock == "lockstep" else 1


def fly_headless_cases(specs: Sequence[StackSpec], timeout_s: float, quiet: bool = False,
                       workers: int | None = None) -> list[FlightRun]:
    """Fly the cases of one comparison, ``workers`` stacks at a time (None: :func:`default_workers`), each
    to its own run directory; flown at once they get their own ports (:func:`case_ports`) and no external
    ground-station output, and one live view is shown at a time (``view`` flies them one after the other).
    The first case to fail stops the others, and its LaunchError is raised; a signal stops them all."""
    n = default_workers(specs[0].clock, len(specs)) if workers is None and specs else (workers or 1)
    if any(s.view for s in specs):
        n = 1
    if n <= 1 or len(specs) <= 1:
        return [fly_headless(s, timeout_s, quiet) for s in specs]
    import dataclasses

    specs = [dataclasses.replace(s, ports=p) for s, p in zip(specs, case_ports(len(specs)))]
    stops = _Stops()
    with _signals(stops.on_signal, _HEADLESS_SIGNALS), ThreadPoolExecutor(min(n, len(specs))) as pool:
        futures = [pool.submit(_fly_stack, s, timeout_s, quiet, stops) for s in specs]
        first = wait(futures, return_when=FIRST_EXCEPTION)
        failed = [f for f in first.done if f.exception() is not None]
        if failed:
            stops.stop(f"another case failed ({failed[0].exception()!s:.80})")
        wait(futures)
    if failed:
        exc = failed[0].exception()
        assert exc is not None
        raise exc
    return [f.result() for f in futures]


def _fly_stack(spec: StackSpec, timeout_s: float, quiet: bool, stops: _Stops) -> FlightRun:
    """One stack until the simulator ends the scenario (or ``stops`` says so); LaunchError otherwise."""
    from windhover.view import with_stack as view_stack

    router = _router(spec, want_console=spec.script is not None)
    viewer = None
    t0 = time.monotonic()
    try:
        console_port = router.endpoint("console").port if spec.script is not None else None
        sup = Supervisor(children(spec, router.vehicle_port, console_port))
        stops.add(sup)   # before anything starts: a stop requested during start-up still stops it
        try:
            router.start()
            sup.start()
            viewer = view_stack.start(spec, router)
            info_path = write_info(spec, sup, router)
            outcome = sup.wait(until=t0 + timeout_s)
        finally:
            sup.stop()
            view_stack.stop(viewer)
    finally:
        router.close()
    wall = time.monotonic() - t0
    if spec.log and spec.mcap:
        write_flight_mcap(spec.run_dir, quiet, outcome.reason)
    d = spec.run_dir
    if outcome.first_exit != "sitl" or outcome.returncodes.get("sitl") != 0:
        why = outcome.reason if outcome.reason != "deadline" else f"no end after {timeout_s:g} s wall time"
        crash = ""
        summ = d / "sitl" / "summary.json"
        if outcome.returncodes.get("sitl") == 3 and summ.exists():
            crash = f"; the helicopter crashed: {json.loads(summ.read_text()).get('crash')}"
        logs = "\n".join(f"  {n} ({d / f'{n}.log'}):\n{_tail(d / f'{n}.log')}"
                         for n in ("sitl", "autopilot", "gcs") if (d / f"{n}.log").exists())
        raise LaunchError(f"scenario {spec.scenario}: {why}{crash}\n{logs}")
    if not quiet:
        print(f"windhover launch: {spec.scenario} ({spec.clock}) flown in {wall:.1f} s wall, logs in {d}",
              file=sys.stderr, flush=True)
    return FlightRun(spec, outcome, wall, json.loads(info_path.read_text()))


def default_timeout(duration_s: float, clock: str, speed: float = 1.0) -> float:
    """Wall-clock limit of one flight: real time (at ``speed``) plus start-up, or lockstep at >= 1/4 real time."""
    return duration_s / speed + 60.0 if clock == "realtime" else 4.0 * duration_s + 60.0


# --------------------------------------------------------------------------- validation

@dataclass(frozen=True)
class Resolved:
    scenario: str
    scenario_name: str
    airframe: str
    duration: float
    airborne: bool
    initial: tuple[float, float, float]


def resolve_names(scenario: str, airframe: str, controller: str | None, duration: float | None) -> Resolved:
    """Check scenario, airframe and controller before any process starts (ConfigError lists valid names)."""
    from sitl.airframe import resolve as resolve_airframe
    from sitl.scenario import load_scenario

    sc = load_scenario(scenario)
    af = airframe or sc.header.airframe
    if not af:
        raise ConfigError("--airframe", "airframe", "no airframe given (command line or the scenario's [scenario])")
    resolve_airframe(af)
    if controller is not None:
        _check_controller(af, controller)
    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        raise ConfigError("--duration", "duration", f"value {duration!r} must be a finite number > 0 s")
    dur = duration if duration is not None else sc.header.duration
    return Resolved(scenario, sc.name, af, dur, bool(sc.initial.airborne), vec3(sc.initial.position_ned))


def _check_controller(airframe: str, controller: str) -> None:
    from autopilot.core import CONTROLLER_NAMES
    from autopilot.flight_control import FlightControl
    from autopilot.params import ParamTable
    from autopilot.vehicle import load_airframe_info

    if controller not in CONTROLLER_NAMES:
        raise ConfigError("--controller", "controller",
                          f"unknown controller {controller!r}; valid names: {', '.join(sorted(CONTROLLER_NAMES))}")
    fc = FlightControl(load_airframe_info(airframe), ParamTable())
    why = fc.check_param("CTL_FB", CONTROLLER_NAMES[controller])
    if why:
        raise ConfigError("--controller", "controller", why)


def default_run_dir(scenario: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"launch-{Path(scenario).stem}-{stamp}"
    d, k = base, 1
    while d.exists():
        k += 1
        d = base.with_name(f"{base.name}-{k}")
    return d


# --------------------------------------------------------------------------- interactive

def _banner(spec: StackSpec, info: dict[str, Any], log: bool) -> str:
    ports = info["ports"]
    kids = info["children"]
    lines = [
        f"windhover launch: scenario {spec.scenario}, airframe {spec.airframe}, clock {spec.clock}"
        f"{f' x{spec.speed:g}' if spec.speed != 1.0 else ''}, seed {spec.seed}",
        f"  simulator  pid {kids.get('sitl')}: RC link udp 127.0.0.1:{ports['rc_udp']}, "
        f"Zenoh {info['zenoh_endpoint']}",
        f"  autopilot  pid {kids.get('autopilot')}: ground-station link via the launcher "
        f"(udp 127.0.0.1:{ports['router_vehicle_udp']})",
    ]
    if ports["gcs_external_udp"]:
        g = ports["gcs_external_udp"]
        lines += [f"  external ground station: MAVLink 2 to udp 127.0.0.1:{g}",
                  f"    QGroundControl: its default UDP link listens on {g}"
                  f"{'' if g == DEFAULT_GCS_PORT else f' (set the port to {g})'}",
                  f"    MAVProxy:       mavproxy.py --master udpin:127.0.0.1:{g}"]
    if spec.console:
        lines.append("  console: below. Stop everything: 'quit' or Ctrl-D in the console, or Ctrl-C twice.")
    else:
        lines.append("  no console. Stop everything: Ctrl-C.")
    lines.append(f"  run directory: {spec.run_dir}" + ("" if log else " (no flight logs; --out DIR records them)"))
    return "\n".join(lines)


def _restore_terminal(tty: Any) -> None:
    """Back to the terminal state saved at start (a console killed mid-draw leaves raw mode and its scroll
    region set)."""
    import termios

    if tty is None:
        return
    with contextlib.suppress(termios.error):
        termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, tty)
    sys.stdout.write("\x1b[r")
    sys.stdout.flush()


def _console_died(spec: StackSpec, console_port: int, rc: int) -> str:
    how = f"killed by {signal.Signals(-rc).name}" if rc < 0 and -rc in signal.valid_signals() else f"status {rc}"
    return (f"windhover launch: the console died ({how}); the autopilot and the simulator fly on, and the "
            f"autopilot's ground-station failsafe acts as configured (FS_GCS_ENABLE, FS_GCS_TIMEOUT, "
            f"FS_GCS_LAND_S: docs/parameters.md)\n"
            f"  attach a new console: {attach_command(spec, console_port)}\n"
            f"  stop the stack: Ctrl-C here, or SIGTERM to pid {os.getpid()}")


def run_interactive(spec: StackSpec) -> int:
    import termios

    from windhover.view import with_stack as view_stack

    viewer = None
    router = _router(spec, want_console=spec.console)
    tty = None
    if sys.stdin.isatty():
        with contextlib.suppress(termios.error):
            tty = termios.tcgetattr(sys.stdin.fileno())
    try:
        console_port = router.endpoint("console").port if spec.console else None
        kids = children(spec, router.vehicle_port, console_port)

        def _on_detach(child: Child, rc: int) -> None:
            assert console_port is not None   # only the console is detachable
            _restore_terminal(tty)
            print(_console_died(spec, console_port, rc), file=sys.stderr, flush=True)

        sup = Supervisor(kids, on_detach=_on_detach)
        last_int = [0.0]

        def _on_int(signum: int, frame: Any) -> None:
            now = time.monotonic()
            # Without a (living) console the first Ctrl-C is the launcher's.
            if not spec.console or sup.detached or now - last_int[0] < DOUBLE_CTRL_C_S:
                sup.request_stop("Ctrl-C")
            else:
                last_int[0] = now
                # The console got this Ctrl-C too (it stops a waiting command); a second one stops all.
                print("\n(windhover launch: Ctrl-C again within 2 s stops the whole stack)", file=sys.stderr,
                      flush=True)

        def _on_term(signum: int, frame: Any) -> None:
            sup.request_stop(f"signal {signal.Signals(signum).name}")

        # Handlers first: a signal during start-up must still stop what has been started.
        with _signals(_on_int, (signal.SIGINT,)), _signals(_on_term, (signal.SIGTERM, signal.SIGHUP)):
            try:
                router.start()
                # The console starts last: the banner is printed before it takes the terminal.
                sup.start([c.name for c in kids if not c.interactive])
                viewer = view_stack.start(spec, router)
                info = json.loads(write_info(spec, sup, router).read_text())
                print(_banner(spec, info, spec.log), file=sys.stderr, flush=True)
                sup.start()
                write_info(spec, sup, router)
                outcome = sup.wait()
            finally:
                sup.stop()
                view_stack.stop(viewer)
    finally:
        router.close()
        _restore_terminal(tty)
    if spec.log and spec.mcap:
        write_flight_mcap(spec.run_dir, stop_reason=outcome.reason)
    first, rcs = outcome.first_exit, outcome.returncodes
    if first == "console" and rcs.get("console") == 0:
        print("windhover launch: console closed; stack stopped", file=sys.stderr)
        return 0
    if first is None:
        print(f"windhover launch: stopped ({outcome.reason}); every process ended", file=sys.stderr)
        return 0
    d = spec.run_dir
    log = d / f"{first}.log"
    print(f"windhover launch: {outcome.reason}; stopped the others\n{_tail(log)}", file=sys.stderr)
    return EXIT_CHILD_FAILED


# --------------------------------------------------------------------------- entry point

def headless_spec(res: Resolved, clock: str, seed: int, ports: Ports, run_dir: Path, duration: float | None = None,
                  controller: str | None = None, params: dict[str, float] | None = None,
                  takeoff: float = DEFAULT_TAKEOFF_M, script: str | None = None, signing_key: str | None = None,
                  speed: float = 1.0, mcap: bool = True) -> StackSpec:
    """The stack of a headless flight of ``res`` (an airborne scenario starts in HOLD at its initial point,
    one on the floor takes off to ``takeoff``); direct mode flies the same description (windhover/direct.py)."""
    return StackSpec(res.scenario, res.airframe, clock, seed, ports, run_dir, duration, controller, dict(params or {}),
                     res.initial if res.airborne else None, None if res.airborne else takeoff, script,
                     signing_key=signing_key, speed=speed, mcap=mcap)


def run(args: argparse.Namespace) -> int:
    if args.headless and args.scenario is None:
        from sitl.scenario import list_scenarios

        raise ConfigError("--scenario", "scenario",
                          f"--headless needs a scenario; valid names: {', '.join(list_scenarios())}")
    if args.compare and not args.headless:
        raise ConfigError("--compare", "compare", "only with --headless")
    if args.workers is not None and (not args.headless or args.workers < 1):
        raise ConfigError("--workers", "workers",
                          f"value {args.workers}: a number of stacks >= 1, with --headless only")
    if args.timeout is not None and not (args.timeout > 0):
        raise ConfigError("--timeout", "timeout", f"value {args.timeout!r} must be > 0 s")
    why = check_speed(args.speed)
    if why is None and args.clock != "realtime" and args.speed != 1.0:
        why = f"value {args.speed:g}: --speed paces the realtime clock; lockstep runs as fast as the autopilot answers"
    if why is not None:
        raise ConfigError("--speed", "speed", why)
    scenario = args.scenario or DEFAULT_SCENARIO
    res = resolve_names(scenario, args.airframe, args.controller, args.duration)
    run_dir = Path(args.out) if args.out else default_run_dir(res.scenario_name)
    ports = resolve_ports(args.zenoh_port, args.rc_port, args.gcs_port)
    params = {} if args.feedforward is None else {"CTL_FF": float(FEEDFORWARDS[args.feedforward])}
    if not args.headless:
        spec = StackSpec(scenario, res.airframe, args.clock, args.seed, ports, run_dir, args.duration,
                         args.controller, params, res.initial if res.airborne else None,
                         console=not args.no_console, signing_key=args.signing_key, log=args.out is not None,
                         speed=args.speed, mcap=not args.no_mcap, view=args.view)
        return run_interactive(spec)

    from windhover import stack_experiments as X

    if args.compare is not None:
        exp = X.experiment_for(res.scenario_name)
        if exp is None or args.compare not in exp.compare:
            raise ConfigError("--compare", "compare", f"scenario {res.scenario_name!r} has no comparison "
                              f"{args.compare!r}; comparisons exist for: {X.comparisons()}")
    if not math.isfinite(res.duration):
        raise ConfigError("--duration", "duration",
                          f"scenario {res.scenario_name} runs until stopped: give --duration S for a headless run")
    base = headless_spec(res, args.clock, args.seed, ports, run_dir, args.duration, args.controller, params,
                         args.takeoff, args.script, args.signing_key, args.speed, mcap=not args.no_mcap)
    if args.view:
        import dataclasses

        base = dataclasses.replace(base, view=args.view)
    timeout = args.timeout if args.timeout is not None else default_timeout(res.duration, args.clock, args.speed)
    redirect = contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext()
    try:
        with redirect:
            result = X.run(base, res, compare=args.compare, timeout_s=timeout, fly=fly_headless, quiet=args.json,
                           fly_cases=lambda specs, t, quiet: fly_headless_cases(specs, t, quiet, args.workers))
    except (LaunchError, X.StackExperimentError) as exc:
        print(f"windhover launch: error: {exc}", file=sys.stderr)
        return EXIT_CHILD_FAILED
    if args.json:
        print(json.dumps({"experiment": result.experiment, "metrics": result.metrics, "report_dir": str(run_dir),
                          "figures": [str(f) for f in result.figures], "metadata": result.metadata},
                         allow_nan=False))
        return 0
    from windhover.experiments.report import format_table

    print(f"{result.experiment} through the stack ({args.clock}, seed {args.seed})")
    if result.table:
        print(format_table(result.table))
    print(f"report: {run_dir}/report.json")
    return 0
