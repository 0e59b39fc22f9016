"""``windhover launch``: the paper-e-gust experiment through the processes and its parity with direct mode
(docs/launch.md, "The experiments through the full stack"), and the interactive stack's shutdown (no orphan
process, every port free)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from support import (
    PtyProcess,
    assert_same_flight,
    free_port,
    headless_report,
    metrics_equal,
    port_is_free,
    run_windhover,
    udp_sink,
    windhover_argv,
    write_scenario,
)

pytestmark = [pytest.mark.timeout(170), pytest.mark.process]

GUST_TICKS = 1100   # 22 s at the 50 Hz RC frame rate


def _launch(*args: str, **kw) -> subprocess.CompletedProcess:
    return run_windhover("launch", *args, timeout=150, **kw)


def _headless(out: Path, *extra: str) -> dict:
    return headless_report(out, "paper-e-gust", *extra)


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    out = tmp_path_factory.mktemp("gust-fb")
    return out, _headless(out)


@pytest.fixture(scope="module")
def compare(tmp_path_factory, direct_runs):
    direct_runs.start("paper-e-gust")   # flies beside the stack (tests/support/cli.py DirectRun)
    out = tmp_path_factory.mktemp("gust-compare")
    return out, _headless(out, "--compare", "ff")


# --------------------------------------------------------------------------- headless report

@pytest.mark.slow
def test_headless_lockstep_json_report(single):
    from sitl.log import load_run
    from windhover.experiments.paper_e import GUST_WINDOW
    from windhover.experiments.registry import ExperimentResult

    out, rep = single
    assert rep["experiment"] == "paper-e-gust"
    m = rep["metrics"]
    # One case (no --compare, feedforward off), in the direct report's metric names.
    assert set(m["peak_dev_m"]) == {"fb"} and set(m["rms_dev_m"]) == {"fb"}
    peak, rms = m["peak_dev_m"]["fb"], m["rms_dev_m"]["fb"]
    assert 0.0 < rms < peak
    assert max(m["peak_axis_m"]["fb"].values()) <= peak + 1e-12
    # The same report is on disk in the registry's format.
    saved = ExperimentResult.load(out)
    assert saved.metrics == m and saved.metadata["mode"] == "stack" == rep["metadata"]["mode"]
    # It really went through the processes: one RC frame per tick, none rejected, lockstep answered.
    st = rep["metadata"]["stack"]["cases"]["fb"]
    assert st["rc_frames"] == GUST_TICKS and st["autopilot_ticks"] == GUST_TICKS
    assert st["rc_rejected"] == 0 and st["t_end_s"] == pytest.approx(22.0)
    # The fans ran: the gust at the helicopter (~10 m/s at 2 m from a 16 m/s-at-1 m fan) was seen.
    assert m["max_wind_m_s"] > 5.0
    # Independent recomputation of the RMS from the raw run log (numpy, not the report code):
    # truth at the 20 ms ticks inside the window, the hold point (0, 0, -1.5) as reference.
    run = load_run(out / "sitl")
    t = run["truth"]["t_us"]
    sel = (t % 20_000 == 0) & (t >= GUST_WINDOW[0] * 1e6) & (t < GUST_WINDOW[1] * 1e6)
    d = np.column_stack([run["truth"]["pn"][sel], run["truth"]["pe"][sel], run["truth"]["pd"][sel] + 1.5])
    dev = np.sqrt((d * d).sum(axis=1))
    assert math.isclose(float(np.sqrt((dev * dev).mean())), rms, rel_tol=1e-9)
    assert math.isclose(float(dev.max()), peak, rel_tol=1e-9)


@pytest.fixture(scope="module")
def direct(direct_runs):
    return direct_runs.get("paper-e-gust")


@pytest.mark.slow
def test_direct_mode_is_the_lockstep_stack(compare, direct):
    """One control path: ``windhover experiment run paper-e-gust`` (direct mode, one process) reports the
    metrics of ``windhover launch --headless --clock lockstep --compare ff`` (three processes) to the last
    bit, because both fly the same flight: every log byte for byte."""
    (s_out, s_rep), (d_out, d_rep) = compare, direct
    metrics_equal(s_rep, d_rep)
    for case in ("fb", "ff", "ff_ext"):
        assert_same_flight(s_out / case, d_out / case)
    m = d_rep["metrics"]
    assert set(m["peak_dev_m"]) == {"fb", "ff", "ff_ext"}
    # The project's claim: its feedforward (ff_ext) cuts the peak and RMS deviation by > 40 % (measured -50 % /
    # -61 % on the plant's own blade-element rotor). The thesis's law as printed (ff) is reported in
    # reduction_pct, not asserted (-6 % / -25 %: docs/experiments.md "paper-e").
    assert m["peak_dev_m"]["ff_ext"] < 0.6 * m["peak_dev_m"]["fb"]
    assert m["rms_dev_m"]["ff_ext"] < 0.6 * m["rms_dev_m"]["fb"]
    red = 100.0 * (1.0 - m["peak_dev_m"]["ff"] / m["peak_dev_m"]["fb"])
    assert red == pytest.approx(m["reduction_pct"]["peak"])
    assert [Path(f).name for f in d_rep["figures"]] == ["paper-e-gust-response.png"]


@pytest.mark.slow
def test_lockstep_flights_are_identical(single, compare):
    """Two lockstep flights of one case give byte-identical flight logs, whatever the scheduling of the
    processes (docs/protocols.md, "Clocks"): the fb run alone, and the fb case of --compare, whose three
    cases flew at once (the launcher's default in lockstep), each stack on its own ports. (Direct mode, the
    cases one after the other in one process, is the same flight too: test_direct_mode_is_the_lockstep_stack.)"""
    from sitl.log import group_bytes
    from windhover.launch import default_workers

    for g in ("truth", "pose", "wind0", "rc_in", "rx_out"):
        assert group_bytes(single[0] / "sitl", g) == group_bytes(compare[0] / "fb" / "sitl", g), g
    cases = [compare[0] / c for c in ("fb", "ff", "ff_ext")]
    ports = [json.loads((d / "launch.json").read_text())["ports"] for d in cases]
    assert len({p["rc_udp"] for p in ports}) == 3 and len({p["zenoh_tcp"] for p in ports}) == 3, ports
    assert all(p["gcs_external_udp"] is None for p in ports), ports
    if default_workers("lockstep", 3) >= 3:
        # All three in the air at once: every stack started (launch.json) before the first ended (its summary).
        started = max((d / "launch.json").stat().st_mtime for d in cases)
        assert started < min((d / "sitl" / "summary.json").stat().st_mtime for d in cases)


@pytest.mark.slow   # ~3 s of process start-up; the everyday loop is at its budget
def test_a_failed_case_stops_the_cases_flying_beside_it(tmp_path):
    """Cases flying at once: one whose simulator cannot start (an unknown airframe) ends the comparison with
    its LaunchError, and the case beside it is stopped (its simulator ended early, on SIGTERM) rather than
    flown to the end of its 600 s."""
    from windhover.launch import LaunchError, case_ports, fly_headless_cases, headless_spec, resolve_names

    sc = write_scenario(tmp_path / "long.toml", "simple", airborne=True, altitude=1.0, duration=600.0)
    res = resolve_names(str(sc), "", None, None)
    ports = case_ports(1)[0]
    good = headless_spec(res, "lockstep", 0, ports, tmp_path / "good")
    bad = dataclasses.replace(headless_spec(res, "lockstep", 0, ports, tmp_path / "bad"), airframe="nope")
    with pytest.raises(LaunchError, match="(sitl|autopilot) exited with status 2") as e:
        fly_headless_cases([good, bad], 300.0, quiet=True, workers=2)
    assert str(tmp_path / "bad") in str(e.value)
    summary = json.loads((tmp_path / "good" / "sitl" / "summary.json").read_text())
    assert summary["t_end_s"] < 600.0, summary


def test_bad_names_are_refused_with_the_valid_ones(capsys):
    from windhover.cli import main

    cases = [
        (["--scenario", "nope"],
         "valid names: fan-gust, hover, lab, paper-a, paper-e-crosswind, paper-e-gust, paper-f"),
        (["--scenario", "paper-e-gust", "--airframe", "nope"], "valid names: bergen, corona, simple"),
        (["--scenario", "paper-e-gust", "--controller", "nope"], "corona-pid"),
        (["--scenario", "paper-e-gust", "--controller", "internal-model"], "allowed: 0 default, 4 corona-pid"),
        (["--scenario", "hover", "--compare", "ff"], "comparisons exist for: paper-e-gust"),
        (["--scenario", "lab"], "give --duration"),
    ]
    for argv, want in cases:
        r = _launch("--headless", *argv)
        assert r.returncode == 2, (argv, r.stderr)
        assert want in r.stderr, (argv, r.stderr)
    with pytest.raises(SystemExit):
        main(["launch", "--zenoh-port", "70000"])
    # Refused before anything is resolved or started (in process: no flight would follow).
    capsys.readouterr()
    assert main(["launch", "--headless", "--scenario", "paper-e-gust", "--workers", "0"]) == 2
    assert "--workers: workers: value 0: a number of stacks >= 1" in capsys.readouterr().err


# --------------------------------------------------------------------------- interactive shutdown

def _alive(pid: int) -> bool:
    """Running, or a zombie leader whose other threads are still exiting: a killed multi-threaded
    process shows its leader as Z while the rest of the group still holds the open sockets."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        if stat.rsplit(")", 1)[1].split()[0] != "Z":
            return True
        return len(os.listdir(f"/proc/{pid}/task")) > 1
    except (FileNotFoundError, ProcessLookupError):
        return False


def _stack_processes(marker: str) -> list[int]:
    """Every process whose command line names this stack's run directory (children, grandchildren)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmd and _alive(int(d.name)):
            found.append(int(d.name))
    return found


def _holders(port: int) -> str:
    """The /proc/net/tcp rows of sockets on ``port`` (state in hex: 0A listen, 06 time-wait), for the report."""
    rows = Path("/proc/net/tcp").read_text().splitlines()[1:]
    return "; ".join(r.strip() for r in rows if r.split()[1].endswith(f":{port:04X}")) or "none listed"


def _wait(pred, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _info(out: Path, names: set[str]) -> dict:
    def ready():
        try:
            info = json.loads((out / "launch.json").read_text())
        except (OSError, json.JSONDecodeError):
            return None
        return info if names <= set(info["children"]) else None
    return _wait(ready, 30.0, f"launch.json with {names}")


def _assert_all_gone(out: Path, info: dict) -> None:
    pids = [info["pid"], *info["children"].values()]
    _wait(lambda: not any(_alive(p) for p in pids), 15.0, f"every stack process to end ({pids})")
    assert _stack_processes(str(out)) == []
    p = info["ports"]
    assert port_is_free(p["zenoh_tcp"], socket.SOCK_STREAM), f"zenoh port still taken: {_holders(p['zenoh_tcp'])}"
    for k in ("rc_udp", "router_vehicle_udp", "console_udp"):
        if p[k]:
            assert port_is_free(p[k], socket.SOCK_DGRAM), f"{k} {p[k]} still taken"


def test_console_stack_stops_everything_when_a_child_dies(tmp_path):
    """The main job on a pty: sitl + autopilot + console; an external station on the GCS port gets
    the vehicle's MAVLink; one Ctrl-C is the console's; killing the autopilot stops everything."""
    gcs_port = free_port(socket.SOCK_DGRAM)
    ext = udp_sink(gcs_port, timeout=0.2)
    out = tmp_path / "run"
    t = PtyProcess(windhover_argv("launch", "--zenoh-port", "0", "--rc-port", "0", "--gcs-port", str(gcs_port),
                                  "--out", str(out)))
    try:
        text = t.expect(b"connected to vehicle", 40.0).decode(errors="replace")
        assert f"udpin:127.0.0.1:{gcs_port}" in text and "QGroundControl" in text
        info = _info(out, {"sitl", "autopilot", "console"})
        # The external ground station receives the autopilot's HEARTBEAT (MAVLink 2, sysid 1, msgid 0).
        def heartbeat():
            try:
                data, _ = ext.recvfrom(4096)
            except TimeoutError:
                return False
            return data[0] == 0xFD and data[5] == 1 and data[7:10] == b"\0\0\0"
        _wait(heartbeat, 10.0, "a HEARTBEAT on the external ground-station port")
        # A single Ctrl-C (to the launcher) does not stop the stack: it belongs to the console.
        os.kill(info["pid"], signal.SIGINT)
        time.sleep(0.5)
        assert t.proc.poll() is None and all(_alive(p) for p in info["children"].values())
        os.kill(info["children"]["autopilot"], signal.SIGKILL)
        assert t.wait(20) == 1
        t.expect(b"autopilot exited with status -9", 5.0)
        _assert_all_gone(out, info)
    finally:
        t.close()
        ext.close()


def test_console_from_a_pipe_runs_and_closing_it_stops_the_stack(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen(windhover_argv("launch", "--zenoh-port", "0", "--rc-port", "0", "--gcs-port", "0",
                                        "--out", str(out)),
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = p.communicate("wait ready 30\nstatus\n", timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stderr
    assert "pre-arm checks ready" in stdout and "console closed" in stderr
    _assert_all_gone(out, json.loads((out / "launch.json").read_text()))


def test_killing_the_launcher_leaves_no_orphan(tmp_path):
    """SIGKILL cannot be caught: the children go because of PR_SET_PDEATHSIG."""
    out = tmp_path / "run"
    p = subprocess.Popen(windhover_argv("launch", "--no-console", "--zenoh-port", "0", "--rc-port", "0",
                                        "--gcs-port", "0", "--out", str(out)), stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        info = _info(out, {"sitl", "autopilot"})
        _wait(lambda: (out / "sitl" / "meta.json").exists(), 20.0, "the simulator's run log")
        p.kill()
        p.wait(5)
        _assert_all_gone(out, info)
    finally:
        if p.poll() is None:
            p.kill()


def test_ctrl_c_stops_a_stack_without_console(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen(windhover_argv("launch", "--no-console", "--zenoh-port", "0", "--rc-port", "0",
                                        "--gcs-port", "0", "--out", str(out)), stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        info = _info(out, {"sitl", "autopilot"})
        _wait(lambda: (out / "sitl" / "meta.json").exists(), 20.0, "the simulator's run log")
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=20)
        assert p.returncode == 0, err
        assert "stopped (Ctrl-C)" in err
        _assert_all_gone(out, info)
        # The simulator ended cleanly (SIGTERM, not SIGKILL): its summary is written.
        assert (out / "sitl" / "summary.json").exists()
    finally:
        if p.poll() is None:
            p.kill()
