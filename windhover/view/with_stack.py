"""``windhover launch --view``: the live view started beside the stack, never part of it.

The viewer is not one of the supervisor's children: its exit (the window closed, no display, the
extra missing) must neither end the flight nor count as a failure, so the launcher starts it here
after the stack and stops it when the stack has stopped. It gets PDEATHSIG and its own process group
(a Ctrl-C in the launcher's terminal is not its), observes the lab read-only (the viewer role on the
stack's Zenoh endpoint), and hears the autopilot's telemetry on its own router output (the launcher's
:class:`~windhover.mavlink_router.GcsRouter` copies the vehicle's traffic to it; the viewer never
sends). Its output goes to ``RUN_DIR/view.log``; with ``--view web`` the launcher prints the web
viewer's address from there when it appears.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from windhover.supervisor import background_child, python_module

VIEW_MODES = ("native", "web")
ROUTER_ENDPOINT = "viewer"
LOG_NAME = "view.log"
URL_WAIT_S = 30.0



def view_argv(spec: Any, mavlink_port: int | None) -> list[str]:
    """The viewer's command line for a launcher's StackSpec (scenario, airframe, Zenoh endpoint, mode)."""
    argv = ["view", "--airframe", spec.airframe, "--scenario", spec.scenario,
            "--mavlink", f"udpin:127.0.0.1:{mavlink_port}" if mavlink_port else "none"]
    if spec.ports.zenoh is not None:
        argv += ["--zenoh-config", str(Path(spec.run_dir) / "zenoh-client.json5")]
    if spec.view == "web":
        argv.append("--web")
    return python_module("windhover", *argv)


def start(spec: Any, router: Any) -> subprocess.Popen[bytes] | None:
    """Start the viewer for ``spec`` (None when ``spec.view`` is unset), told on stderr."""
    if not getattr(spec, "view", None):
        return None
    port = next((e.port for e in router.endpoints if e.name == ROUTER_ENDPOINT), None)
    log = Path(spec.run_dir) / LOG_NAME
    with open(log, "wb") as out:
        proc = subprocess.Popen(view_argv(spec, port), stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT, preexec_fn=background_child)
    print(f"windhover launch: viewer pid {proc.pid} ({spec.view}; output in {log})", file=sys.stderr, flush=True)
    if spec.view == "web":
        threading.Thread(target=_announce_url, args=(proc, log), daemon=True).start()
    return proc


def _announce_url(proc: subprocess.Popen[bytes], log: Path) -> None:
    end = time.monotonic() + URL_WAIT_S
    while time.monotonic() < end and proc.poll() is None:
        try:
            for line in log.read_text(errors="replace").splitlines():
                if "web viewer at " in line:
                    print(f"windhover launch: {line.split('windhover view: ', 1)[-1]}", file=sys.stderr, flush=True)
                    return
        except OSError:
            return
        time.sleep(0.2)


def stop(proc: subprocess.Popen[bytes] | None, timeout: float = 3.0) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout)
