"""Start a set of child processes as one unit and never leave orphans behind.

Every child gets ``PR_SET_PDEATHSIG(SIGTERM)`` (Linux), so it is terminated
even if the supervisor itself is killed with SIGKILL. A background child also
gets its own process group, so a Ctrl-C in the terminal reaches only the
supervisor (and the interactive child, which shares the terminal's
foreground group: it must, to read the keyboard). The supervisor stops the
children in reverse start order: SIGTERM, a grace period, then SIGKILL (to
the whole process group of a background child, in case it forked).

The grace period (:data:`GRACE_S`) is short: every windhover process ends
within 1.5 s of its SIGTERM whatever it is doing (windlink/shutdown.py), so
the whole stack is down within 2 s of the supervisor's; a second stop request
(a second SIGTERM to the launcher) SIGKILLs every child at once
(:meth:`Supervisor.escalate`).

When any *required* child exits while the others run, the supervisor stops
all of them and reports which child ended first and with what status. An
optional child (a ground-station script) may end with status 0 without
ending the run; a non-zero status ends it like a required child's exit. A
*detachable* child (the launcher's console) is the other way round: its clean
exit (status 0, the operator quit) ends the run, its death (a signal, a crash,
any other status) does not: the supervisor tells ``on_detach`` and the others
run on (the flight survives its ground station, docs/launch.md).
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

PR_SET_PDEATHSIG = 1
GRACE_S = 1.6      # SIGTERM -> SIGKILL; a child's own deadline is 1.5 s (windlink.shutdown.GRACE_S)


def _set_pdeathsig() -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass  # not Linux: the supervisor's own stop() is then the only guarantee


def background_child() -> None:  # runs in the child between fork and exec
    _set_pdeathsig()
    os.setpgrp()


def _interactive_child() -> None:
    # Stays in the terminal's foreground process group (a background group would get SIGTTIN).
    _set_pdeathsig()


@dataclass
class Child:
    name: str
    argv: list[str]
    interactive: bool = False   # inherits the terminal (the console)
    log_path: str | None = None
    required: bool = True       # False: a clean exit (status 0) does not end the run
    detachable: bool = False    # True: only a clean exit ends the run; a death goes to on_detach
    proc: subprocess.Popen | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Outcome:
    first_exit: str | None      # name of the child that ended the run (None: stopped by us / deadline)
    returncodes: dict[str, int | None]
    reason: str = ""            # why the run ended, for the operator


class Supervisor:
    def __init__(self, children: Sequence[Child], grace_s: float = GRACE_S,
                 on_detach: Callable[[Child, int], None] | None = None) -> None:
        names = [c.name for c in children]
        if len(set(names)) != len(names):
            raise ValueError(f"supervisor: child names must be unique, got {names}")
        self.children = list(children)
        self.grace_s = grace_s
        self.on_detach = on_detach
        self.detached: dict[str, int] = {}   # detachable children that died, and their status
        self._stopping = False
        self._stop_reason: str | None = None

    def start(self, only: Sequence[str] | None = None) -> None:
        """Start the children not yet started (those named in ``only``, else all) in order; if one
        cannot be started, stop those already running."""
        try:
            for c in self.children:
                if c.proc is None and (only is None or c.name in only):
                    self._spawn(c)
        except OSError:
            self.stop()
            raise

    def _spawn(self, c: Child) -> None:
        out = None
        if c.log_path and not c.interactive:
            out = open(c.log_path, "ab")  # noqa: SIM115 - owned by the child's lifetime
        try:
            c.proc = subprocess.Popen(
                c.argv,
                stdin=None if c.interactive else subprocess.DEVNULL,
                stdout=None if c.interactive else out,
                stderr=None if c.interactive else (subprocess.STDOUT if out else None),
                preexec_fn=_interactive_child if c.interactive else background_child,
            )
        finally:
            if out:
                out.close()

    def pids(self) -> dict[str, int]:
        return {c.name: c.proc.pid for c in self.children if c.proc}

    def request_stop(self, reason: str) -> None:
        """Ask :meth:`wait` to stop everything (safe to call from a signal handler); a second request
        ends every child at once (:meth:`escalate`)."""
        if self._stop_reason is None:
            self._stop_reason = reason
        else:
            self.escalate()

    def escalate(self) -> None:
        """SIGKILL every child still running (the whole process group of a background child) now;
        safe in a signal handler (no waiting, no Popen locks)."""
        for c in self.children:
            p = c.proc
            if p is None or p.returncode is not None:
                continue
            try:
                if c.interactive:
                    os.kill(p.pid, signal.SIGKILL)
                else:
                    os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    def wait(self, until: float | None = None, poll_s: float = 0.05) -> Outcome:
        """Block until a child ends the run, a stop is requested or the deadline (monotonic)
        passes; then stop the rest."""
        first: str | None = None
        reason = ""
        done: set[str] = set()
        try:
            while first is None:
                for c in self.children:
                    if c.proc is None or c.name in done:
                        continue
                    rc = c.proc.poll()
                    if rc is None:
                        continue
                    done.add(c.name)
                    if c.detachable and rc != 0:
                        self.detached[c.name] = rc
                        if self.on_detach is not None:
                            self.on_detach(c, rc)
                        continue
                    if c.required or rc != 0:
                        first = c.name
                        reason = f"{c.name} exited with status {rc}"
                        break
                if first is not None:
                    break
                if self._stop_reason is not None:
                    reason = self._stop_reason
                    break
                if until is not None and time.monotonic() >= until:
                    reason = "deadline"
                    break
                time.sleep(poll_s)
        finally:
            self.stop()
        return Outcome(first, {c.name: (c.proc.returncode if c.proc else None) for c in self.children}, reason)

    def stop(self) -> None:
        """SIGTERM every running child (reverse start order), wait the grace period, SIGKILL the rest."""
        if self._stopping:
            return
        self._stopping = True
        alive = [(c, c.proc) for c in reversed(self.children) if c.proc is not None and c.proc.poll() is None]
        for _, proc in alive:
            try:
                proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + self.grace_s
        for c, proc in alive:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    if c.interactive:
                        proc.kill()
                    else:
                        os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()
        for c in self.children:
            if c.proc is not None and not c.interactive:
                # Anything a child forked into its group dies with it.
                try:
                    os.killpg(c.proc.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass


def python_module(module: str, *args: str) -> list[str]:
    """argv that runs ``python -m module args`` with this interpreter."""
    return [sys.executable, "-m", module, *args]
