"""The Rerun viewer the recording goes to, bound to 127.0.0.1 only.

The Rerun Python SDK's own servers (``rr.serve_grpc``, ``rr.serve_web_viewer``, ``rr.spawn``) listen
on every interface (0.0.0.0; checked with rerun-sdk 0.46: neither takes a bind address). The ``rerun``
executable shipped in the same wheel does take one (``--bind``), so the viewer runs it as a child
process: ``--bind 127.0.0.1`` for its gRPC server and, with ``--serve-web``, for its web-viewer server
too, and the SDK sends to it with ``connect_grpc``. The child gets PDEATHSIG (it ends with the viewer)
and its own process group; its memory is bounded (``--server-memory-limit`` / ``--memory-limit``: Rerun
drops the oldest data beyond it). ``RERUN_ANALYTICS=0``: no usage reports (there is no network anyway).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

from windhover.supervisor import background_child

LOOPBACK = "127.0.0.1"
START_TIMEOUT_S = 20.0
SERVER_MEMORY = "512MiB"


class ViewerError(RuntimeError):
    """The Rerun viewer could not be started (no binary, no display, a port taken)."""


def rerun_binary() -> Path:
    """The ``rerun`` executable of the installed rerun-sdk (package ``rerun_cli``)."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or not spec.origin:
        raise ViewerError("the rerun executable (package rerun_cli of rerun-sdk) is not installed")
    exe = Path(spec.origin).parent / "rerun"
    if not exe.is_file():
        raise ViewerError(f"the rerun executable is missing at {exe}")
    return exe



def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


@dataclass
class ViewerProcess:
    proc: subprocess.Popen[bytes]
    grpc_port: int
    web_port: int | None
    log_path: Path | None

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{LOOPBACK}:{self.grpc_port}/proxy"

    @property
    def web_url(self) -> str | None:
        if self.web_port is None:
            return None
        return f"http://{LOOPBACK}:{self.web_port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 3.0) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout)


def _listening(port: int) -> bool:
    try:
        socket.create_connection((LOOPBACK, port), 0.2).close()
        return True
    except OSError:
        return False


def start(web: bool, grpc_port: int = 0, web_port: int = 0, log_path: Path | None = None) -> ViewerProcess:
    """Start the viewer: the native window (``web`` False; needs a display) or the web viewer's servers;
    returns once its gRPC port accepts connections (ViewerError with its output otherwise)."""
    if not web and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerError("no display for the native viewer (DISPLAY and WAYLAND_DISPLAY unset): use --web "
                          "(the browser viewer on 127.0.0.1) or --save FILE.rrd")
    gp = grpc_port or free_port()
    argv = [str(rerun_binary()), "--bind", LOOPBACK, "--port", str(gp)]
    wp: int | None = None
    if web:
        wp = web_port or free_port()
        argv += ["--serve-web", "--web-viewer-port", str(wp), "--server-memory-limit", SERVER_MEMORY]
    else:
        argv += ["--memory-limit", "25%", "--server-memory-limit", SERVER_MEMORY, "--expect-data-soon"]
    env = dict(os.environ, RERUN_ANALYTICS="0")
    out = open(log_path, "wb") if log_path is not None else subprocess.DEVNULL   # noqa: SIM115 - the child's
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, env=env,
                            preexec_fn=background_child)
    if log_path is not None and not isinstance(out, int):
        out.close()
    vp = ViewerProcess(proc, gp, wp, log_path)
    end = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < end:
        if proc.poll() is not None:
            tail = log_path.read_text(errors="replace")[-600:] if log_path is not None else ""
            raise ViewerError(f"the rerun viewer exited with status {proc.returncode}: {tail.strip()}")
        if _listening(gp) and (wp is None or _listening(wp)):
            return vp
        time.sleep(0.05)
    vp.stop()
    raise ViewerError(f"the rerun viewer did not listen on {LOOPBACK}:{gp} within {START_TIMEOUT_S:g} s")
