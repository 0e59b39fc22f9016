"""One mission through the real processes, commanded by a pymavlink ground station: arm, take off to 1 m,
hold, land, disarm; and the hold's position error (the simulator's truth against the autopilot's reference)."""

from __future__ import annotations

import math
import socket
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sitl.log import load_run
from windlink.mavlink_link import mavlink as M

from support.autopilot import Gcs, prearm_ok, start_autopilot
from support.ports import free_port
from support.sitl import start_sitl

# (seconds into the hold, what, value): "fan" switches lab fan 1 on (1) or off (0) over the lab link;
# any other name is a PARAM_SET of that parameter.
Event = tuple[float, str, float]


def gust_events(gusts: Sequence[tuple[float, float]]) -> list[Event]:
    """Fan 1 on and off at the (on, off) times, in seconds into the hold."""
    return [e for a, b in gusts for e in ((a, "fan", 1.0), (b, "fan", 0.0))]


def fly_mission(tmp: Path, name: str, scenario: Path, airframe: str = "corona", clock: str = "lockstep",
                params: dict[str, float] | None = None, events: Sequence[Event] = (), arm_after_s: float = 0.0,
                hold_s: float = 30.0, hold_pad_s: float = 2.5) -> dict[str, Any]:
    """Arm (once ``arm_after_s`` of simulation have passed), take off to 1 m, hold ``hold_s`` + ``hold_pad_s``
    (a margin for windows that end past ``hold_s``; timed on the ground station's view of simulation time,
    which reaches a time only after the autopilot flew it), land, disarm, wait for the landed state;
    ``params`` go in a parameter file, ``events`` happen during the hold.

    Events are timed from the hold's start, not on the scenario's clock: a lockstep run goes as fast as the
    autopilot answers while the ground station waits in wall time, so the simulation time of the hold is
    not known in advance."""
    from groundstation.lab import LabLink

    sitl = start_sitl(tmp, name, scenario, clock=clock, airframe=airframe)
    gp = free_port(socket.SOCK_DGRAM)
    g = Gcs(gp)
    args: tuple[str, ...] = ()
    if params:
        pf = tmp / f"{name}.params"
        pf.write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))
        args = ("--params", str(pf))
    ap = start_autopilot(tmp, name, sitl, airframe=airframe, gcs_port=gp, args=args)
    lab = LabLink(str(tmp / f"{name}_ap_zenoh.json5")) if any(w == "fan" for _, w, _ in events) else None
    t_switch_ms = None
    heartbeat = None
    try:
        heartbeat = g.wait(lambda: g.last("HEARTBEAT"), 30, "first HEARTBEAT")
        g.wait(lambda: prearm_ok(g), 30, "pre-arm checks")
        if arm_after_s:
            g.wait(lambda: g.sim_ms() > arm_after_s * 1000, 30, f"{arm_after_s} s of simulation")
        a = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert a.result == M.MAV_RESULT_ACCEPTED, a
        a = g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)
        assert a.result == M.MAV_RESULT_ACCEPTED, a
        g.wait(lambda: any("mode: HOLD" in t for t in g.texts), 60, "HOLD")
        t_hold = g.sim_ms()
        for at, what, value in sorted(events):
            g.wait(lambda at=at: g.sim_ms() >= t_hold + at * 1000, 60, f"{at} s into the hold")
            if what == "fan":
                assert lab is not None
                lab.fan(1, "on" if value else "off")
                continue
            n0 = g.count("PARAM_VALUE")
            g.conn.mav.param_set_send(1, 1, what.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
            g.wait(lambda n0=n0, what=what, value=value: any(
                m.param_id == what and m.param_value == value for m in g.msgs["PARAM_VALUE"][n0:]),
                10, f"PARAM_VALUE {what}")
            t_switch_ms = g.sim_ms()
        g.wait(lambda: g.sim_ms() >= t_hold + (hold_s + hold_pad_s) * 1000, 90, f"{hold_s} s hold")
        a = g.command(M.MAV_CMD_NAV_LAND)
        assert a.result == M.MAV_RESULT_ACCEPTED, a
        g.wait(lambda: not g.armed(), 60, "disarm after landing")
        g.wait(lambda: g.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND, 10, "on ground")
        # The mode report may follow the disarmed HEARTBEAT by a telemetry pass (and the station's reader may
        # lag when it shares the interpreter with another flight's): the texts are taken once it is in.
        g.wait(lambda: any("mode: DISARMED" in t for t in g.texts), 10, "the STATUSTEXT mode: DISARMED")
    finally:
        texts = list(g.texts)
        if lab is not None:
            lab.close()
        ap.stop()
        sitl.stop()
        g.close()
    return {"ticks": ap.ticks(), "run": load_run(sitl.log_dir), "texts": texts, "summary": ap.summary(),
            "stderr": ap.stderr(), "t_switch_ms": t_switch_ms, "heartbeat": heartbeat, "ap": ap}


def hold_errors(res: dict[str, Any], t_from_s: float = 0.0, span_s: float = 30.0) -> dict[str, float]:
    """Truth position minus the autopilot's reference over the HOLD ticks in [t0 + t_from_s, t0 + t_from_s +
    span_s], t0 the first HOLD tick: horizontal peak and RMS, vertical peak, mean north and down errors."""
    ticks = [t for t in res["ticks"] if t.mode == "HOLD"]
    assert ticks, "no HOLD ticks in the autopilot log"
    t0 = ticks[0].t_us + int(t_from_s * 1e6)
    ticks = [t for t in ticks if t0 <= t.t_us <= t0 + span_s * 1e6]
    tr = res["run"].groups["truth"]
    tt = tr["t_us"]
    e = []
    for t in ticks:
        i = min(int(np.searchsorted(tt, t.t_us)), len(tt) - 1)
        e.append((tr["pn"][i] - t.ref[0], tr["pe"][i] - t.ref[1], tr["pd"][i] - t.ref[2]))
    ea = np.array(e)
    exy = np.hypot(ea[:, 0], ea[:, 1])
    return {"xy_peak": float(exy.max()), "xy_rms": float(math.sqrt(np.mean(exy ** 2))),
            "z_peak": float(np.abs(ea[:, 2]).max()), "mean_n": float(ea[:, 0].mean()),
            "mean_d": float(ea[:, 2].mean()), "span_s": (ticks[-1].t_us - t0) * 1e-6, "n": len(ticks)}
