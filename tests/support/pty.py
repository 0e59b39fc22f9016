"""A process on a pseudo-terminal, as a user's terminal runs it: a reader thread collects all it prints.

Two ways to wait: :meth:`PtyProcess.expect` finds bytes (escape sequences included) after a cursor
and moves the cursor past them, so a sequence of expectations matches in order; :meth:`search`
finds a regular expression in the printed text (ANSI sequences and carriage returns removed)
after a mark.
"""

from __future__ import annotations

import codecs
import fcntl
import os
import pty
import re
import signal
import struct
import subprocess
import termios
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


class PtyProcess:
    """``argv`` in its own session on a ``rows`` x ``cols`` pty (stdin, stdout and stderr)."""

    def __init__(self, argv: Sequence[str], rows: int = 40, cols: int = 120, env: Mapping[str, str] | None = None,
                 cwd: Path | str | None = None) -> None:
        self.argv = list(argv)
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
        self.proc = subprocess.Popen(self.argv, stdin=slave, stdout=slave, stderr=slave, cwd=cwd,
                                     env=dict(env) if env is not None else None, start_new_session=True)
        os.close(slave)
        self._raw = bytearray()
        self._text = ""
        self._cursor = 0
        self._lock = threading.Lock()
        self._eof = threading.Event()
        self._closed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        dec = codecs.getincrementaldecoder("utf-8")("replace")
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                data = b""   # EIO: the slave side closed (the process ended)
            if not data:
                self._eof.set()
                return
            with self._lock:
                self._raw += data
                self._text += ANSI.sub("", dec.decode(data)).replace("\r", "")

    @property
    def raw(self) -> bytes:
        """Everything printed so far, as bytes."""
        with self._lock:
            return bytes(self._raw)

    @property
    def text(self) -> str:
        """Everything printed so far, without ANSI sequences and carriage returns."""
        with self._lock:
            return self._text

    def mark(self) -> int:
        """The current end of :attr:`text` (a ``start`` for :meth:`search`)."""
        with self._lock:
            return len(self._text)

    def send(self, data: bytes | str) -> int:
        """Type ``data``; returns the :attr:`text` mark just before it."""
        m = self.mark()
        os.write(self.master, data.encode() if isinstance(data, str) else data)
        return m

    def expect(self, what: bytes, timeout: float = 20.0) -> bytes:
        """Wait for ``what`` after the cursor; move the cursor past it and return the output up to its end."""
        end = time.monotonic() + timeout
        while True:
            eof = self._eof.is_set()
            with self._lock:
                i = self._raw.find(what, self._cursor)
                if i >= 0:
                    seen = bytes(self._raw[self._cursor:i + len(what)])
                    self._cursor = i + len(what)
                    return seen
                tail = bytes(self._raw[-2000:])
                since = self._printed_lines(self._cursor)
            if eof:
                raise AssertionError(f"the pty closed before {what!r}; printed since: {since!r}; last output {tail!r}")
            if time.monotonic() > end:
                raise AssertionError(f"{what!r} not seen in {timeout} s; printed since: {since!r}; "
                                     f"last output {tail!r}")
            time.sleep(0.01)

    def _printed_lines(self, start: int, most: int = 30) -> list[str]:
        """The console's lines in the raw output after ``start`` without its redrawn status bar (saved-cursor
        ESC 7 ... ESC 8 blocks), which otherwise fills a failure's tail and hides what was printed."""
        raw = bytes(self._raw[start:]).decode("utf-8", "replace")
        lines = ANSI.sub("", re.sub(r"\x1b7.*?\x1b8", "", raw, flags=re.S)).replace("\r", "").split("\n")
        return [ln for ln in lines if ln.strip()][-most:]

    def search(self, pattern: str, timeout: float = 30.0, start: int = 0) -> re.Match[str]:
        """The first match of ``pattern`` in :attr:`text` after ``start``; AssertionError with the tail."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        while True:
            eof = self._eof.is_set()
            m = rx.search(self.text, start)
            if m:
                return m
            if eof:
                raise AssertionError(f"{self.argv[0]} ended (status {self.proc.poll()}) before {pattern!r}; "
                                     f"last output:\n{self.text[-2500:]}")
            if time.monotonic() > end:
                raise AssertionError(f"the output never matched {pattern!r} within {timeout} s; "
                                     f"last output:\n{self.text[-2500:]}")
            time.sleep(0.05)

    def wait(self, timeout: float) -> int:
        """The process's exit status (subprocess.TimeoutExpired after ``timeout``)."""
        return self.proc.wait(timeout)

    def close(self, grace: float = 0.0) -> None:
        """End the session if it still runs (SIGTERM to its group and ``grace`` s to go, then SIGKILL)
        and close the terminal."""
        if self.proc.poll() is None and grace > 0.0:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(grace)
            except subprocess.TimeoutExpired:
                pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
        if not self._closed:
            self._closed = True
            self._reader.join(2)   # it ends on the EIO of the closed slave side, before the descriptor goes
            os.close(self.master)
