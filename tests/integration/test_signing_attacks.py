"""Attacks on MAVLink 2 signing (issue 15) against the real processes, in lockstep, with one key.

An attacker on the same machine has no key but can send to and receive on any loopback UDP port it
binds: forged future-stamped frames (console, router), a capture through the launcher's router, a
captured console frame replayed to the RC port, a PARAM_SET captured before an autopilot restart
replayed into the new process, a simulator started long after its transmitter, and key files the
processes must refuse. docs/protocols.md "Signing" says what holds and why.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from groundstation.connection import VehicleLink
from windlink import mavlink_link as ml
from windlink.mavlink_link import mavlink as M

from support import (
    Autopilot,
    Gcs,
    Ground,
    Sitl,
    free_port,
    gust_scenario,
    start_autopilot,
    start_sitl,
    trim_pwm,
    write_scenario,
)

pytestmark = [pytest.mark.timeout(150), pytest.mark.process, pytest.mark.slow]

KEY = hashlib.sha256(b"windhover signing attacks").digest()
TICKS_PER_S = 100_000          # signing timestamps count 10 us
UDP = socket.SOCK_DGRAM
RESTART_WAIT_S = 12.0          # capture to restart: more than windlink's RESTART_TOLERANCE_S


@pytest.fixture
def keyfile(tmp_path: Path) -> Path:
    p = tmp_path / "key"
    p.write_text(KEY.hex() + "\n")
    p.chmod(0o600)
    return p


def _forged_vehicle_heartbeats() -> list[bytes]:
    """What an attacker without the key can make: a HEARTBEAT claiming to come from the vehicle (1/1),
    stamped 1000 s ahead, once per link id (it does not need to know which one the vehicle uses),
    with a signature made from a key of its own."""
    m = M.MAVLink(None, srcSystem=1, srcComponent=1)
    m.signing.secret_key = os.urandom(32)
    m.signing.sign_outgoing = True
    hb = m.heartbeat_encode(M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 0, M.MAV_STATE_STANDBY)
    out = []
    for lid in range(256):
        m.signing.link_id = lid
        m.signing.timestamp = ml.signing_timestamp() + 1000 * TICKS_PER_S
        out.append(hb.pack(m))
    return out


def _send_all(frames: list[bytes], port: int) -> None:
    with socket.socket(socket.AF_INET, UDP) as s:
        for i, f in enumerate(frames):
            s.sendto(f, ("127.0.0.1", port))
            if i % 16 == 15:
                time.sleep(0.002)     # paced, so the receiver's socket buffer does not overflow


def _stop(ap: Autopilot | None, sitl: Sitl) -> None:
    if ap is not None:
        ap.stop()
    sitl.proc.terminate()
    try:
        sitl.proc.wait(15)
    finally:
        sitl.kill()


def _introduce(g: Gcs, what: str = "the vehicle's HEARTBEAT") -> None:
    """udpin: the autopilot answers whoever sent the last accepted frame."""
    g.wait(lambda: g.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
           or g.last("HEARTBEAT"), 60, what)


def _read_param(g: Gcs, name: str) -> float:
    """PARAM_REQUEST_READ, re-sent every 2 s as a station does (the parameter protocol's retry), until its
    PARAM_VALUE arrives (15 s in all): UDP carries either frame at most once."""
    n0 = g.count("PARAM_VALUE")
    sent = [0.0]

    def echo() -> Any:
        if time.monotonic() - sent[0] > 2.0:
            g.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            sent[0] = time.monotonic()
        with g.lock:
            return next((m for m in g.msgs.get("PARAM_VALUE", [])[n0:] if m.param_id == name), None)
    return g.wait(echo, 15, f"PARAM_VALUE {name}").param_value


def _sitl_summary(sitl: Sitl) -> dict[str, Any]:
    return json.loads((sitl.log_dir / "summary.json").read_text())


# --------------------------------------------------------------------------- the console

def test_forged_future_frames_do_not_blind_the_console(tmp_path: Path, keyfile: Path) -> None:
    """pymavlink records a frame's timestamp before it checks the signature: 256 forged frames (one per
    link id) would make every later real vehicle frame look old, and the console would go blind."""
    sc = gust_scenario(tmp_path / "console.toml", duration=3000.0, gusts=())
    sitl = start_sitl(tmp_path, "console", sc, clock="lockstep", key_file=keyfile)
    port = free_port(UDP)
    ap = start_autopilot(tmp_path, "console", sitl, gcs_port=port, args=("--signing-key", str(keyfile)))
    console = VehicleLink(f"udpin:127.0.0.1:{port}", KEY)
    try:
        console.wait_vehicle(60.0)
        _send_all(_forged_vehicle_heartbeats(), port)
        t_forged = time.monotonic()
        assert console.wait_for(lambda t: t.link.last_heartbeat > t_forged + 1.0, 30.0), \
            "the console stopped hearing the vehicle after the forged frames"
        # All seen and refused as forged (loopback UDP may drop a few under load).
        assert console.signing is not None and console.signing.rejected["bad_signature"] >= 200
    finally:
        console.close()
        _stop(ap, sitl)


# --------------------------------------------------------------------------- the launcher's router

def _launch(tmp_path: Path, keyfile: Path, gcs_port: int, console: bool) -> tuple[subprocess.Popen, dict]:
    """``windhover launch`` in lockstep with the key; an external station on ``gcs_port``; the console
    (reading commands from a pipe that stays open) when asked. No flight.mcap: writing it when the stack
    stops took ~3 s, and the MCAP is not these tests' subject (test_mcap_log.py's)."""
    sc = gust_scenario(tmp_path / "launch.toml", duration=3000.0, gusts=())
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "windhover", "launch", "--scenario", str(sc), "--clock", "lockstep",
            "--zenoh-port", "0", "--rc-port", "0", "--gcs-port", str(gcs_port), "--signing-key", str(keyfile),
            "--out", str(out), "--no-mcap"]
    if not console:
        argv.append("--no-console")
    p = subprocess.Popen(argv, stdin=subprocess.PIPE if console else subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=(tmp_path / "launch_stderr.txt").open("w"), text=True)
    want = {"sitl", "autopilot"} | ({"console"} if console else set())
    end = time.monotonic() + 60
    while time.monotonic() < end:
        try:
            info = json.loads((out / "launch.json").read_text())
            if want <= set(info["children"]):
                return p, info
        except (OSError, json.JSONDecodeError):
            pass
        if p.poll() is not None:
            break
        time.sleep(0.1)
    p.kill()
    raise AssertionError(f"launch did not come up: {(tmp_path / 'launch_stderr.txt').read_text()[-2000:]}")


def _end_launch(p: subprocess.Popen) -> None:
    if p.stdin is not None:
        p.stdin.close()                       # the console's end of input stops the stack
    else:
        p.send_signal(2)                      # SIGINT: without a console one Ctrl-C stops it
    try:
        p.wait(30)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(10)


def test_forged_future_frames_through_the_router_do_not_blind_an_external_station(tmp_path: Path,
                                                                                 keyfile: Path) -> None:
    """A pymavlink station (as MAVProxy or a script) on the external port: the router must not pass it
    forged vehicle frames, which its own check would record before finding the signature wrong."""
    gp = free_port(UDP)
    station = Gcs(gp, key=KEY)
    p, info = _launch(tmp_path, keyfile, gp, console=False)
    try:
        station.wait(lambda: station.count("HEARTBEAT") > 0, 60, "the vehicle's HEARTBEAT at the external station")
        _send_all(_forged_vehicle_heartbeats(), info["ports"]["router_vehicle_udp"])
        n = station.count("HEARTBEAT")
        station.wait(lambda: station.count("HEARTBEAT") >= n + 3, 30, "vehicle heartbeats after the forged frames")
    finally:
        station.close()
        _end_launch(p)


# The thief sends every few ms, so it is always the last sender an address-learning router saw; in 2 s
# such a router would pass it ~20 vehicle frames (LOCAL_POSITION_NED alone streams at 10 Hz) from the
# console's port and 4 heartbeats of the station (2 Hz) and 2 of the console (1 Hz) from the vehicle port.
THIEF_S = 2.0


def test_a_process_that_sends_to_the_router_receives_no_signed_frame(tmp_path: Path, keyfile: Path) -> None:
    """The old router answered whoever last sent to its vehicle port (station traffic) and to the
    console's port (vehicle traffic). An unprivileged socket sends junk and unsigned heartbeats to
    both ports for THIEF_S and must receive nothing, while the stations keep flying."""
    gp = free_port(UDP)
    station = Gcs(gp, key=KEY)
    p, info = _launch(tmp_path, keyfile, gp, console=True)
    thief = socket.socket(socket.AF_INET, UDP)
    thief.bind(("127.0.0.1", 0))
    thief.settimeout(0.005)
    mav = ml._make_mav(1, 1, None)
    unsigned = mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
    ports = [info["ports"]["router_vehicle_udp"], info["ports"]["console_udp"]]
    got: list[bytes] = []
    try:
        station.wait(lambda: station.count("HEARTBEAT") > 0, 60, "the vehicle's HEARTBEAT at the external station")
        end = time.monotonic() + THIEF_S
        while time.monotonic() < end:
            for port in ports:
                thief.sendto(b"\xfd\x09\x00\x00\x00hello", ("127.0.0.1", port))
                thief.sendto(unsigned, ("127.0.0.1", port))
            try:
                while True:
                    got.append(thief.recvfrom(65535)[0])
            except TimeoutError:
                pass
        n = station.count("HEARTBEAT")
        station.wait(lambda: station.count("HEARTBEAT") >= n + 2, 30, "the station to keep hearing the vehicle")
    finally:
        thief.close()
        station.close()
        _end_launch(p)
    signed = [d for d in got if len(d) > 2 and d[0] == 0xFD and d[2] & 1]
    assert got == [], f"{len(got)} datagrams ({len(signed)} signed) reached the thief"


# --------------------------------------------------------------------------- the RC link

def test_a_console_frame_replayed_to_the_rc_port_is_refused(tmp_path: Path, keyfile: Path) -> None:
    """The console and the RC transmitter are both 255/190: with one link id for both links, a captured
    console frame (newer than the transmitter's stamps) made the receiver refuse the transmitter."""
    sc = gust_scenario(tmp_path / "xlink.toml", duration=3000.0, gusts=())
    sitl = start_sitl(tmp_path, "xlink", sc, clock="lockstep", key_file=keyfile)
    gp = free_port(UDP)
    ap = start_autopilot(tmp_path, "xlink", sitl, gcs_port=gp, gcs_mode="udpin",
                         args=("--signing-key", str(keyfile)))
    g = Gcs(gp, key=KEY, url=f"udpout:127.0.0.1:{gp}")
    cap = socket.socket(socket.AF_INET, UDP)
    cap.bind(("127.0.0.1", 0))
    try:
        _introduce(g)
        g.wait(lambda: g.sim_ms() > 1000, 60, "simulation time to pass")
        # The real console, talking to "a vehicle" that is the attacker's socket: its signed heartbeats.
        r = subprocess.run([sys.executable, "-m", "windhover", "gcs", "--connect",
                            f"udpout:127.0.0.1:{cap.getsockname()[1]}", "--signing-key", str(keyfile),
                            "--timeout", "2", "-c", "status"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 3, r.stderr           # no vehicle answered, as expected
        cap.setblocking(False)
        frames = []
        while True:
            try:
                frames.append(cap.recvfrom(4096)[0])
            except BlockingIOError:
                break
        assert frames and all(f[2] & 1 for f in frames), "the console sent no signed frame"
        _send_all(frames, sitl.rc_port)
        t0 = g.sim_ms()
        g.wait(lambda: g.sim_ms() > t0 + 3000, 60, "simulation time to go on after the replay")
    finally:
        cap.close()
        g.close()
        _stop(ap, sitl)
    rej = _sitl_summary(sitl)["rejected"]
    assert rej["wrong_link"] >= len(frames) and rej["replay"] == 0, rej


def test_a_simulator_started_long_after_its_transmitter_accepts_it(tmp_path: Path, keyfile: Path) -> None:
    """Stamps that count from the transmitter's start fall behind the wall clock: a receiver started
    60 s later refused every frame. The transmitter's stamps here started 120 s ago (its time stamp
    origin, not a sleep)."""
    sc = write_scenario(tmp_path / "late.toml", duration=2.0)
    sitl = start_sitl(tmp_path, "late", sc, clock="lockstep", key_file=keyfile)
    trim = trim_pwm()
    g = Ground(sitl, lambda tick: trim, key=KEY)
    assert g.rc is not None
    g.rc.mav.signing.timestamp = ml.signing_timestamp() - 120 * TICKS_PER_S
    try:
        g.serve(timeout=30)
        assert sitl.wait(15) == 0, sitl.stderr()
    finally:
        g.close()
        sitl.kill()
    s = _sitl_summary(sitl)
    assert s["rejected"]["replay"] == 0, s["rejected"]


# --------------------------------------------------------------------------- key files

def _key(tmp_path: Path, kind: str) -> Path:
    if kind == "directory":
        return tmp_path
    p = tmp_path / kind
    data = {"world-writable": KEY.hex() + "\n", "63 hex digits": KEY.hex()[:63] + "\n",
            "32 characters": "p" * 32}[kind]
    p.write_text(data)
    p.chmod(0o666 if kind == "world-writable" else 0o600)
    return p


@pytest.mark.parametrize("command, kind, expect", [
    ("sitl", "directory", "is a directory, not a signing key file"),
    ("autopilot", "directory", "is a directory, not a signing key file"),
    ("gcs", "world-writable", "writable by its group and other users (mode 0666)"),
    ("gcs", "63 hex digits", "a line of 63 hex digits"),
    ("launch", "32 characters", "ambiguous, the raw 32-byte key or a passphrase"),
])
def test_every_process_refuses_a_bad_key_file_with_a_clear_error(tmp_path: Path, command: str, kind: str,
                                                                  expect: str) -> None:
    kf = str(_key(tmp_path, kind))
    sc = str(write_scenario(tmp_path / "k.toml", duration=0.5))
    argv = {"sitl": ["--scenario", sc, "--clock", "lockstep", "--rc", "udpin:127.0.0.1:0"],
            "autopilot": ["--airframe", "corona", "--rc", "udpout:127.0.0.1:9", "--gcs", "udpout:127.0.0.1:9"],
            "gcs": ["--connect", "udpin:127.0.0.1:0", "--timeout", "1", "-c", "status"],
            "launch": ["--headless", "--scenario", sc, "--clock", "lockstep", "--zenoh-port", "0", "--rc-port", "0",
                       "--gcs-port", "0", "--out", str(tmp_path / "run")]}[command]
    r = subprocess.run([sys.executable, "-m", "windhover", command, *argv, "--signing-key", kf],
                       capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    assert expect in r.stderr, r.stderr[-3000:]


# --------------------------------------------------------------------------- restarts

class _Capture:
    """The first half of the restart test, done when the module's first test starts (the fixture below), so
    that the module's other tests run in the RESTART_WAIT_S between the capture and the restart, not a
    sleep: a lockstep simulator and the first autopilot process (udpin on ``gcs_port``) with the key; its
    station's PARAM_SET of FS_GCS_TIMEOUT captured as it was sent and obeyed; the first autopilot stopped
    and its port held (so no other test's ephemeral port takes it) until the second starts. Failures are
    kept for the restart test, which raises them: they are not the first test's."""

    def __init__(self, tmp: Path) -> None:
        self.error: Exception | None = None
        self.sitl: Sitl | None = None
        self.first: Autopilot | None = None
        self.hold: socket.socket | None = None
        self.tmp = tmp
        self.keyfile = tmp / "key"
        self.keyfile.write_text(KEY.hex() + "\n")
        self.keyfile.chmod(0o600)
        self.key_args = ("--signing-key", str(self.keyfile))
        try:
            sc = gust_scenario(tmp / "restart.toml", duration=3000.0, gusts=())
            self.sitl = start_sitl(tmp, "restart", sc, clock="lockstep", key_file=self.keyfile)
            self.gcs_port = gp = free_port(UDP)
            self.first = start_autopilot(tmp, "first", self.sitl, gcs_port=gp, gcs_mode="udpin", args=self.key_args)
            s1 = Gcs(gp, key=KEY, url=f"udpout:127.0.0.1:{gp}")
            try:
                _introduce(s1)
                self.default = _read_param(s1, "FS_GCS_TIMEOUT")
                msg = s1.conn.mav.param_set_encode(1, 1, b"FS_GCS_TIMEOUT", self.default + 2.0,
                                                   M.MAV_PARAM_TYPE_REAL32)
                s1.conn.mav.send(msg)
                self.captured = bytes(msg.get_msgbuf())
                self.t_captured = time.time()
                self.obeyed = _read_param(s1, "FS_GCS_TIMEOUT")     # the first process obeyed it
            finally:
                s1.close()
            self.first.stop()
            self.hold = socket.socket(socket.AF_INET, UDP)
            self.hold.bind(("127.0.0.1", gp))
        except Exception as exc:  # noqa: BLE001 - raised by the restart test (see the class docstring)
            self.error = exc

    def release_port(self) -> None:
        if self.hold is not None:
            self.hold.close()
            self.hold = None

    def close(self) -> None:
        self.release_port()
        if self.sitl is not None:
            _stop(self.first, self.sitl)


@pytest.fixture(scope="module", autouse=True)
def restart_capture(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_Capture]:
    cap = _Capture(tmp_path_factory.mktemp("restart"))
    try:
        yield cap
    finally:
        cap.close()


def test_a_param_set_captured_before_an_autopilot_restart_does_not_replay(restart_capture: _Capture) -> None:
    """A PARAM_SET the station sent to the first autopilot process, replayed into the second (started
    more than the restart tolerance, 10 s, after the capture): refused; the parameter keeps its value.
    (The capture was made when the module started: :class:`_Capture`.)"""
    cap = restart_capture
    if cap.error is not None:
        raise cap.error
    assert cap.sitl is not None
    assert cap.obeyed == cap.default + 2.0                     # the first process obeyed it
    gp = cap.gcs_port
    time.sleep(max(0.0, cap.t_captured + RESTART_WAIT_S - time.time()))
    assert time.time() - cap.t_captured >= RESTART_WAIT_S
    cap.release_port()
    ap = start_autopilot(cap.tmp, "second", cap.sitl, gcs_port=gp, gcs_mode="udpin", args=cap.key_args)
    s2: Gcs | None = None
    try:
        end = time.monotonic() + 60
        while "GCS udpin:" not in ap.stderr() and time.monotonic() < end:
            time.sleep(0.1)
        s2 = Gcs(gp, key=KEY, url=f"udpout:127.0.0.1:{gp}")
        _introduce(s2, "the restarted vehicle's HEARTBEAT")
        assert _read_param(s2, "FS_GCS_TIMEOUT") == cap.default
        _send_all([cap.captured], gp)
        assert _read_param(s2, "FS_GCS_TIMEOUT") == cap.default, "the captured PARAM_SET replayed"
    finally:
        if s2 is not None:
            s2.close()
        ap.stop()
    assert ml.RESTART_TOLERANCE_S < RESTART_WAIT_S
