"""The bergen (Paper A) and simple (Papers D/F) controllers of the autopilot: in process, the flight-control
adapters against independent computations; through the real processes in lockstep, missions whose hold
errors stay within the stated bounds (docs/flight-tests.md, which also tells how the bounds were set)."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from autopilot.control.lqr import LqrController, load_design
from autopilot.control.surrogate import Surrogate
from autopilot.flight_control import (
    BERGEN_LQR_FILE,
    BERGEN_SURROGATE_FILE,
    BUMP_AVG_TICKS,
    TICK_S,
    FlightControl,
    State,
)
from autopilot.modes import Reference
from autopilot.params import ParamTable
from autopilot.vehicle import load_airframe_info
from windlink.frames import quat_from_euler, quat_mul

from support import assert_frame_per_tick, fan, fly_mission, gust_events, hold_errors, mast_anemometer, write_scenario
from support.flights_at_once import FlownAtOnce, selected

pytestmark = pytest.mark.timeout(150)

HOLD_S = 30.0


# --- part 1: the adapters, in process ---------------------------------------------------------

def _fc(airframe: str, **params: float) -> FlightControl:
    p = ParamTable()
    for k, v in params.items():
        assert p.set(k, v) is None
    return FlightControl(load_airframe_info(airframe), p)


def _trim_state(dx: tuple[float, ...] = (0.0,) * 12) -> tuple[State, list[float]]:
    """The bergen LQR's trim state moved by a rigid-body perturbation; (State, full 13-state x)."""
    d, _ = load_design(BERGEN_LQR_FILE)
    x = list(d.x_trim[:13])
    x[0:3] = [dx[0], dx[1], -1.0 + dx[2]]
    x[3:6] = list(dx[3:6])
    x[6:10] = list(quat_mul(x[6:10], (1.0, 0.5 * dx[6], 0.5 * dx[7], 0.5 * dx[8])))
    n = math.sqrt(sum(v * v for v in x[6:10]))
    x[6:10] = [v / n for v in x[6:10]]
    x[10:13] = list(dx[9:12])
    return State(tuple(x[0:3]), tuple(x[3:6]), tuple(x[6:10]), tuple(x[10:13])), x


REF = Reference((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), 0.0, True, 1.0)
PERTURB = (0.3, -0.2, 0.1, 0.2, 0.1, -0.1, 0.02, -0.03, 0.05, 0.1, -0.05, 0.02)


def test_bergen_lqr_matches_paper_a_controller() -> None:
    """At heading 0 the adapter's feedback is paper-a's LqrController (u = u_e - K e), unclipped."""
    fc = _fc("bergen")
    d, meta = load_design(BERGEN_LQR_FILE)
    ref_ctrl = LqrController(d, [(-math.inf, math.inf)] * 4)
    s, x = _trim_state(PERTURB)
    got = fc.ad.feedback(s, REF)
    want = ref_ctrl(x, REF.pos)
    assert got == pytest.approx(want, abs=1e-12)
    # The perturbation moves every control (the law is not trivially the trim).
    assert min(abs(a - b) for a, b in zip(got, d.u_trim)) > 1e-4
    # At the trim state the output is the trim.
    s0, _ = _trim_state()
    assert fc.ad.feedback(s0, REF) == pytest.approx(d.u_trim, abs=1e-12)
    assert fc.description == "lqr, feedforward off"


def test_bergen_lqr_heading_invariance() -> None:
    """The same error seen at heading 60 deg (state and reference turned together about the
    reference point) gives the same controls as at heading 0: gains act in the heading frame."""
    fc = _fc("bergen")
    s, _ = _trim_state(PERTURB)
    u0 = fc.ad.feedback(s, REF)
    psi = math.radians(60.0)
    c, sn = math.cos(psi), math.sin(psi)
    qz = quat_from_euler(0.0, 0.0, psi)

    def rot(v: tuple[float, float, float]) -> tuple[float, float, float]:
        return (c * v[0] - sn * v[1], sn * v[0] + c * v[1], v[2])

    p = rot((s.pos[0], s.pos[1], 0.0))
    s_rot = State((p[0], p[1], s.pos[2]), rot(s.vel), tuple(quat_mul(qz, s.quat)), s.rates)
    ref_rot = Reference(REF.pos, REF.vel, psi, True, 1.0)
    assert fc.ad.feedback(s_rot, ref_rot) == pytest.approx(u0, abs=1e-9)
    # Ignoring the heading (reference at yaw 0) would give a different, wrong command.
    assert max(abs(a - b) for a, b in zip(fc.ad.feedback(s_rot, REF), u0)) > 1e-3


def test_bergen_heading_reference_turns_at_bounded_rate() -> None:
    """After takeoff the heading reference starts at the measured heading (the rotor turned the
    helicopter on the skids) and turns to the commanded one at BERGEN_YAW_RATE, the short way."""
    from autopilot.flight_control import BERGEN_YAW_RATE

    fc = _fc("bergen")
    ad = fc.ad
    s0, _ = _trim_state()

    def at_heading(deg: float) -> State:
        return State(s0.pos, s0.vel, tuple(quat_mul(quat_from_euler(0.0, 0.0, math.radians(deg)), s0.quat)),
                     s0.rates)

    for start, target, sign in ((80.0, 0.0, -1.0), (-170.0, 170.0, -1.0)):
        ad.reset()
        ref = Reference(REF.pos, REF.vel, math.radians(target), True, 1.0)
        s = at_heading(start)
        y0 = ad.heading(s, ref, TICK_S)
        assert math.degrees(y0) == pytest.approx(start + sign * math.degrees(BERGEN_YAW_RATE * TICK_S), abs=1e-6)
        assert ad.yaw_rate_ref == pytest.approx(sign * BERGEN_YAW_RATE)
        turn = abs(math.remainder(math.radians(target - start), 2 * math.pi))
        n = math.ceil(turn / (BERGEN_YAW_RATE * TICK_S))
        for _ in range(n):
            y = ad.heading(s, ref, TICK_S)
        assert y == pytest.approx(math.radians(target)) and ad.yaw_rate_ref == 0.0
        # The short way: -170 -> 170 deg passes through 180, 20 deg, not 340.
        assert n <= math.ceil(math.radians(80.0) / (BERGEN_YAW_RATE * TICK_S))


def test_bergen_trim_feedforward_is_surrogate_difference() -> None:
    """u_ff = T(w_x) - T(0) (5.6) on the wind along the heading; clipped to the network's fit range."""
    fc = _fc("bergen", CTL_FF=1)
    sur = Surrogate.load(BERGEN_SURROGATE_FILE)
    s, _ = _trim_state()
    w = (-4.0, 0.0, 0.0)
    out = fc.step(s, REF, w, 1.0, TICK_S)
    fb = fc.ad.feedback(s, REF)
    uff = [a - b for a, b in zip(sur([-4.0]), sur([0.0]))]
    assert [out[n] for n in fc.names] == pytest.approx([a + b for a, b in zip(fb, uff)], abs=1e-12)
    # A head wind: less collective (translational lift), nose-down longitudinal cyclic (lean into it).
    assert uff[0] < -1e-3 and uff[2] > 1e-3
    # Wind from behind (outside the fit range, w_x > 0) is clipped to the range's end (0): no ff.
    lo, hi = fc.ad.wind_range
    assert hi <= 1e-9 < 3.0
    assert fc.ad.feedforward(s, (3.0, 0.0, 0.0)) == pytest.approx(fc.ad.feedforward(s, (hi, 0.0, 0.0)))
    assert fc.ad.ff_clipped == 1
    # The weight (anemometer fade-out) scales it; FF off ignores the wind.
    half = fc.step(s, REF, w, 0.5, TICK_S)
    assert half["collective"] == pytest.approx(fb[0] + 0.5 * uff[0], abs=1e-12)


def test_bergen_rc_wiring_without_sitl() -> None:
    """The autopilot's RC map (its own vehicle file) and the simulated receiver's (the airframe file) agree:
    the trim survives the PWM round trip within one microsecond of quantisation."""
    from sitl.airframe import load_airframe

    info = load_airframe_info("bergen")
    fc = FlightControl(info, ParamTable())
    d, _ = load_design(BERGEN_LQR_FILE)
    u = dict(zip(fc.names, d.u_trim))
    pwm = fc.pwm(u)
    back = load_airframe("bergen").rc_map.controls_from_pwm(pwm)
    lsb = {n: (hi - lo) / 1000.0 for n, (lo, hi) in zip(fc.names, fc.ad.limits)}
    for n in fc.names:
        assert abs(back[n] - u[n]) <= 0.5 * lsb[n] + 1e-12, (n, back[n], u[n])
    up = dict(u, lateral=u["lateral"] + 0.05, longitudinal=u["longitudinal"] + 0.05, collective=u["collective"] + 0.05)
    p2 = fc.pwm(up)
    assert p2[0] < pwm[0] and p2[1] < pwm[1] and p2[2] > pwm[2]   # reversed, reversed, normal


def test_controller_choices_checked_per_airframe() -> None:
    b, s = _fc("bergen"), _fc("simple")
    assert b.check_param("CTL_FB", 3) is None and b.check_param("CTL_FF", 1) is None
    assert "not available for bergen" in b.check_param("CTL_FB", 1)
    assert "not available for bergen" in b.check_param("CTL_FF", 2)
    assert s.check_param("CTL_FB", 2) is None
    assert "not available for simple" in s.check_param("CTL_FF", 1)


def _switch_run(bump_s: float, ticks_after: int = 60) -> tuple[list[float], list[float], float]:
    """Bergen at a steady perturbed state in a 4 m/s head wind: FF off for 20 ticks (the heading
    reference settles in the first 7), then trim on. Returns the collective per tick, the
    feedforward's collective, and the bump time."""
    fc = _fc("bergen", CTL_BUMP_S=bump_s)
    s, _ = _trim_state(PERTURB)
    w = (-4.0, 0.0, 0.0)
    col = []
    for _ in range(20):
        col.append(fc.step(s, REF, w, 1.0, TICK_S)["collective"])
    assert fc.p.set("CTL_FF", 1) is None
    for _ in range(ticks_after):
        col.append(fc.step(s, REF, w, 1.0, TICK_S)["collective"])
    return col, fc.ad.last_ff, bump_s


def test_bumpless_feedforward_switch_decays_linearly() -> None:
    col, uff, T = _switch_run(1.0)
    assert abs(uff[0]) > 1e-3
    n = round(T / TICK_S)
    # At the switch the output does not move; then it moves by u_ff (1 - k dt / T) ... to u_ff.
    assert col[20] == pytest.approx(col[19], abs=1e-12)
    for k in range(n + 5):
        w = max(0.0, 1.0 - k * TICK_S / T)
        assert col[20 + k] == pytest.approx(col[19] + (1.0 - w) * uff[0], abs=1e-12)
    steps = [abs(b - a) for a, b in zip(col[19:], col[20:])]
    assert max(steps) <= abs(uff[0]) * TICK_S / T + 1e-12
    # Control: without the transfer the whole feedforward arrives in one tick.
    col0, uff0, _ = _switch_run(0.0)
    assert col0[20] - col0[19] == pytest.approx(uff0[0], abs=1e-12)


def test_bumpless_transfer_uses_means_not_one_chattering_sample() -> None:
    """A chattering old output (+-0.2 rad every other tick about 0.05): the transfer starts from the
    mean of its last BUMP_AVG_TICKS outputs, not from the extreme that came last (0.25)."""
    fc = _fc("bergen", CTL_BUMP_S=1.0)
    s, _ = _trim_state()
    chatter = iter([0.05 + (0.2 if k % 2 else -0.2) for k in range(200)])
    real_step = fc.ad.step

    def chattering(*a: object, **kw: object) -> dict[str, float]:
        out = real_step(*a, **kw)   # type: ignore[arg-type]
        return dict(out, lateral=next(chatter))
    fc.ad.step = chattering   # type: ignore[method-assign]
    for _ in range(20):
        fc.step(s, REF, None, 1.0, TICK_S)
    assert fc.p.set("CTL_FF", 1) is None   # a switch; the new side chatters alike
    first = fc.step(s, REF, (-4.0, 0.0, 0.0), 1.0, TICK_S)["lateral"]
    sent = [0.05 + (0.2 if k % 2 else -0.2) for k in range(20)]
    assert first == pytest.approx(sum(sent[-BUMP_AVG_TICKS:]) / BUMP_AVG_TICKS, abs=1e-12)
    assert abs(first - sent[-1]) > 0.1


def _simple_state(t: float) -> State:
    return State((0.1 * math.sin(t), -0.05, -1.0 + 0.02 * math.cos(t)), (0.05, 0.0, 0.01),
                 tuple(quat_from_euler(0.02, -0.01, 0.0)), (0.0, 0.01, 0.0))


def _simple_switch(bump_s: float) -> tuple[FlightControl, list[dict[str, float]], float]:
    fc = _fc("simple", CTL_BUMP_S=bump_s)
    ref = Reference((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), 0.0, True, 1.0)
    outs = []
    t = 0.0
    for _ in range(50):
        outs.append(fc.step(_simple_state(t), ref, None, 1.0, TICK_S))
        t += TICK_S
    assert fc.description.startswith("cascade-pid")
    assert fc.p.set("CTL_FB", 2) is None
    for _ in range(50):
        outs.append(fc.step(_simple_state(t), ref, None, 1.0, TICK_S))
        t += TICK_S
    assert fc.description.startswith("internal-model") and fc.switches == 1
    return fc, outs, t


def test_simple_pid_to_internal_model_bumpless_and_gain_change_keeps_state() -> None:
    fc, outs, t = _simple_switch(0.5)
    _, raw, _ = _simple_switch(0.0)
    names = fc.names
    pid_step = {n: abs(outs[49][n] - outs[48][n]) for n in names}
    jump = {n: abs(outs[50][n] - outs[49][n]) for n in names}
    jump_raw = {n: abs(raw[50][n] - raw[49][n]) for n in names}
    # Without the transfer the internal model's first output is far from the PID's last ...
    assert jump_raw["T_M"] > 1.0 and max(jump_raw[n] for n in ("a", "b")) > 0.005, jump_raw
    # ... with it, the step is of the order of the PID's own tick-to-tick change (the transfer
    # starts from the mean of the last 5 PID outputs, 2 ticks behind on this slow ramp), and a
    # fifth of the raw jump wherever there is one to cancel (more than 10 PID steps: with the
    # autopilot's attitude gains both controllers command a within 4 mrad of each other here).
    for n in names:
        assert jump[n] <= 3.0 * pid_step[n] + 1e-9, (n, jump, pid_step)
        if jump_raw[n] > 10.0 * pid_step[n]:
            assert jump[n] <= 0.2 * jump_raw[n] + 1e-12, (n, jump, jump_raw)
    assert sum(jump_raw[n] > 10.0 * pid_step[n] for n in names) >= 3, (jump_raw, pid_step)
    ref = Reference((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), 0.0, True, 1.0)
    # A gain change of the same controller keeps its state; a parameter it does not use is ignored.
    st = fc.ad.st
    assert fc.p.set("FS_GCS_TIMEOUT", 7.0) is None
    fc.step(_simple_state(t), ref, None, 1.0, TICK_S)
    assert fc.switches == 1
    assert fc.p.set("IM_GAIN", 2.0) is None
    fc.step(_simple_state(t), ref, None, 1.0, TICK_S)
    assert fc.switches == 2 and fc.ad.ctrl.k.gamma == (2.0,) * 4
    assert fc.ad.st is not st and fc.ad.st is not None
    assert type(fc.ad.st) is type(st)


def _integrators(ad) -> tuple:
    st = ad.st
    if hasattr(st, "xi_z"):   # internal model: internal models, Psi_hat, the eta integrators
        return (st.xi_z, st.psi2, st.xi_x, st.xi_y, st.eta_x, st.eta_y, st.eta_q)
    if hasattr(st, "yaw_integral"):
        return (st.integral, st.yaw_integral)
    return (st.integral,)


@pytest.mark.parametrize("airframe, fb", [("simple", 1), ("simple", 2), ("corona", 0)])
def test_on_the_skids_integrators_and_adaptation_hold(airframe: str, fb: int) -> None:
    """Reference.integrate False (LAND, skids in contact): every integrator, internal model and
    adaptation state stays where it was while the error persists; with it True the same error
    moves them (so the check can fail), and the commands of that tick are the same either way."""
    fc = _fc(airframe, CTL_FB=fb)
    below = Reference((0.0, 0.0, -0.2), (0.0, 0.0, 0.3), 0.0, True, 1.0)   # 0.2 m below the vehicle
    s = State((0.05, -0.03, -0.4), (0.0, 0.0, 0.0), tuple(quat_from_euler(0.01, -0.01, 0.0)), (0.0, 0.0, 0.0))
    for _ in range(5):
        fc.step(s, below, None, 1.0, TICK_S)
    held = Reference(below.pos, below.vel, 0.0, True, 1.0, integrate=False)
    before = _integrators(fc.ad)
    saved = fc.ad.st
    out_held = [fc.step(s, held, None, 1.0, TICK_S) for _ in range(50)]
    assert _integrators(fc.ad) == before
    fc.ad.st = saved
    out_free = fc.step(s, below, None, 1.0, TICK_S)
    assert out_free == pytest.approx(out_held[0], rel=1e-12, abs=1e-12)
    for _ in range(49):
        fc.step(s, below, None, 1.0, TICK_S)
    assert _integrators(fc.ad) != before


def test_controller_fault_falls_back_to_the_default_feedback_and_is_reported() -> None:
    """The internal model's attitude law divides by q0^2 + q3^2 (10.31-10.32): upside down it
    raises. The tick is flown by the cascade PID (finite commands), the fault is one event, the
    fallback stays until CTL_FB is set again. A NaN state faults the PID as well: the last good
    command is held and the process goes on."""
    fc = _fc("simple", CTL_FB=2)
    t = 0.0
    for _ in range(10):
        good = fc.step(_simple_state(t), REF, None, 1.0, TICK_S)
        t += TICK_S
    inverted = State((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(ZeroDivisionError):
        fc.ad.ctrl.step(fc.ad.st, _meas(inverted), TICK_S)
    out = fc.step(inverted, REF, None, 1.0, TICK_S)
    assert all(math.isfinite(v) for v in out.values()), out
    assert fc.faults == 1 and len(fc.events) == 1, fc.events
    assert fc.events[0].startswith("controller fault: internal-model: ZeroDivisionError"), fc.events
    assert "switched to cascade-pid" in fc.events[0]
    assert fc.description == "cascade-pid, feedforward off, after a controller fault"
    fc.events.clear()
    good = fc.step(_simple_state(t), REF, None, 1.0, TICK_S)
    assert fc.faults == 1 and not fc.events
    nan = State((math.nan, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    held = [fc.step(nan, REF, None, 1.0, TICK_S) for _ in range(3)]
    assert held == [good] * 3 and fc.faults == 4 and len(fc.events) == 1, fc.events   # one report a run
    assert fc.events[0].startswith("controller fault: cascade-pid: ")
    assert fc.events[0].endswith("its state reset; that faulted too: holding the last command")
    assert fc.p.set("IM_GAIN", 3.0) is None       # another parameter: still the fallback
    fc.step(_simple_state(t), REF, None, 1.0, TICK_S)
    assert fc.description.startswith("cascade-pid")
    assert fc.check_param("CTL_FB", 2) is None and fc.p.set("CTL_FB", 2) is None   # PARAM_SET, same value
    fc.step(_simple_state(t), REF, None, 1.0, TICK_S)
    assert fc.description == "internal-model, feedforward off"


def _meas(s: State):
    from autopilot.control.internal_model import Measurement

    return Measurement(pos=(s.pos[0] - REF.pos[0], s.pos[1] - REF.pos[1], s.pos[2] - REF.pos[2]),
                       vel=s.vel, quat=s.quat, rates=s.rates)


# --- part 2: flights of the real processes ------------------------------------------------------

def _scenario(path: Path, airframe: str, duration: float, extra: str = "") -> Path:
    """``airframe`` on the floor at the origin, the Vicon at 100 Hz, then ``extra`` (wind, sensors)."""
    return write_scenario(path, airframe, airborne=False, altitude=0.0, duration=duration, extra=extra, vicon_hz=100)


def fly(tmp: Path, name: str, airframe: str, scenario: Path, params: dict[str, float] | None = None,
        switch: tuple[float, str, float] | None = None,
        gusts: tuple[tuple[float, float], ...] = (), clock: str = "lockstep", hold_s: float = HOLD_S,
        hold_pad_s: float = 2.5) -> dict:
    """:func:`support.fly_mission` with ``switch`` = (seconds into the hold, parameter, value), a PARAM_SET in
    flight, and fan 1's ``gusts`` (on, off) in seconds into the hold, commanded over the lab link."""
    events = gust_events(gusts) + ([switch] if switch else [])
    return fly_mission(tmp, name, scenario, airframe=airframe, clock=clock, params=params, events=events,
                       hold_s=hold_s, hold_pad_s=hold_pad_s)


def check_mission(res: dict) -> None:
    texts = res["texts"]
    order = ["mode: ARMED", "mode: TAKEOFF", "mode: HOLD", "mode: LAND", "touchdown", "mode: DISARMED"]
    idx = [next((i for i, t in enumerate(texts) if o in t), -1) for o in order]
    assert -1 not in idx and idx == sorted(idx), texts
    tr = res["run"].groups["truth"]
    assert abs(tr["vd"][-1]) < 0.05 and tr["pd"][-1] > -0.4    # at rest on the skids
    s = res["summary"]
    assert s["mode"] == "DISARMED" and s["arms"] == 1, s
    assert res["run"].summary["rejected"]["pwm_out_of_range"] == 0
    assert res["run"].summary.get("crash") is None


def _steps_across(res: dict, names: tuple[str, ...], n: int = 5) -> tuple[dict[str, float], dict[str, float]]:
    """Mean of each control over the ``n`` ticks after the in-flight switch minus the mean over the
    ``n`` ticks before it (single-tick noise averages out); and, for scale, the 95th percentile of
    the same statistic's magnitude at every other HOLD tick (the controllers' own activity)."""
    m = re.search(r"\[\s*([0-9.]+)\] (CTL_FF|CTL_FB) [0-9.]+ -> [0-9.]+", res["stderr"])
    assert m, res["stderr"][-2000:]
    t_sw = round(float(m.group(1)) * 1e6)
    ticks = res["ticks"]
    k = next(i for i, t in enumerate(ticks) if t.t_us > t_sw)   # first tick with the new value
    c = np.array([t.controls[:len(names)] for t in ticks])

    def stat(i: int) -> np.ndarray:
        return c[i:i + n].mean(axis=0) - c[i - n:i].mean(axis=0)

    hold = [i for i, t in enumerate(ticks) if t.mode == "HOLD" and abs(i - k) > 4 * n]
    others = np.abs(np.array([stat(i) for i in hold[n:-n]]))
    p95 = np.percentile(others, 95, axis=0)
    at = stat(k)
    return dict(zip(names, map(float, at))), dict(zip(names, map(float, p95)))


# Stated bounds, bergen in the fan's gusts (three 4 s gusts of a fan 2.5 m north blowing south, ~11 m/s
# on its axis at the helicopter, commanded 2, 10 and 18 s into the hold).
# characterisation: measured LQR 0.47 / 0.34 / 0.45 m (horizontal peak, RMS, vertical peak)
BERGEN_XY_PEAK, BERGEN_XY_RMS, BERGEN_Z_PEAK = 0.65, 0.45, 0.6
# characterisation: measured LQR + trim feedforward 0.61-0.71 / 0.34-0.43 / 0.10-0.11 m
BERGEN_FF_XY_PEAK, BERGEN_FF_XY_RMS, BERGEN_FF_Z_PEAK = 0.9, 0.55, 0.2
GUSTS = ((2.0, 6.0), (10.0, 14.0), (18.0, 22.0))


def _bergen_gust_scenario(tmp: Path) -> Path:
    """A fan 2.5 m north at the 1 m hover height (skids 0.33 m) blowing south, the mast anemometer on the
    fan's axis behind the helicopter, off the rotor disc."""
    return _scenario(tmp / "bergen_gust.toml", "bergen", 300.0,
                     fan((2.5, 0.0, -1.3)) + mast_anemometer((-1.2, 0.0, -1.3)))


def _lockstep_flights() -> dict[str, tuple[str, Callable[[Path], dict]]]:
    """The module's lockstep missions: flight -> (the test that judges it, the flight in a directory)."""
    flights: dict[str, tuple[str, Callable[[Path], dict]]] = {
        "bg": ("test_bergen_lqr_holds_in_fan_gusts",
               lambda tmp: fly(tmp, "bg", "bergen", _bergen_gust_scenario(tmp), gusts=GUSTS)),
        "bgff": ("test_bergen_lqr_trim_feedforward_in_fan_gusts",
                 lambda tmp: fly(tmp, "bgff", "bergen", _bergen_gust_scenario(tmp), params={"CTL_FF": 1},
                                 gusts=GUSTS)),
        "si": ("test_simple_internal_model_holds_in_exosystem",
               lambda tmp: fly(tmp, "si", "simple", _simple_scenario(tmp), params={"CTL_FB": 2, "IM_GAIN": 5})),
        "sw": ("test_simple_pid_to_internal_model_in_flight",
               lambda tmp: fly(tmp, "sw", "simple", _simple_scenario(tmp), switch=(5.0, "CTL_FB", 2.0))),
    }
    for bump_s in BUMP_S:
        flights[f"bs{int(bump_s)}"] = (
            f"test_bergen_feedforward_switch_in_flight[{bump_s}]",
            lambda tmp, b=bump_s: fly(tmp, f"bs{int(b)}", "bergen", _bergen_steady_scenario(tmp),
                                      params={"CTL_BUMP_S": b, "CTL_FF": 1}, switch=(15.0, "CTL_FF", 0.0)))
    for fb in STILL_FB:
        flights[f"still{fb}"] = (
            f"test_simple_flapping_does_not_chatter_in_still_air[{fb}]",
            lambda tmp, fb=fb: fly(tmp, f"still{fb}", "simple", _scenario(tmp / "simple_still.toml", "simple", 300.0),
                                   params={"CTL_FB": fb}))
    return flights


@pytest.fixture(scope="module")
def flights(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> FlownAtOnce[dict]:
    """The lockstep missions of the selected tests, flown at once (support/flights_at_once.py: each test
    judges its own flight; the real-time test flies after them, alone)."""
    todo = _lockstep_flights()
    names = selected(request, {f: test for f, (test, _) in todo.items()})
    dirs = {f: tmp_path_factory.mktemp(f) for f in names}   # here: the factory is not thread-safe
    return FlownAtOnce({f: (lambda f=f: todo[f][1](dirs[f])) for f in names})


@pytest.mark.slow
@pytest.mark.process
def test_bergen_lqr_holds_in_fan_gusts(flights: FlownAtOnce[dict]) -> None:
    """bergen, LQR only, in the fan's gusts: the hold error within the BERGEN_* bounds, and the gusts did move it."""
    res = flights["bg"]
    check_mission(res)
    err = hold_errors(res)
    print(f"bergen lqr, gusts: {err}")
    assert res["summary"]["controller"] == "lqr, feedforward off"
    assert err["span_s"] >= HOLD_S - 0.05
    lab = res["run"].groups["lab"]
    assert lab["fan1_actual"].max() > 0.8      # the gusts blew during the hold
    assert err["xy_peak"] < BERGEN_XY_PEAK and err["xy_rms"] < BERGEN_XY_RMS and err["z_peak"] < BERGEN_Z_PEAK, err
    # The gusts did move it (the bound is not met by a helicopter that never felt them).
    assert err["xy_peak"] > 0.2 and err["z_peak"] > 0.2, err


@pytest.mark.slow
@pytest.mark.process
def test_bergen_lqr_trim_feedforward_in_fan_gusts(flights: FlownAtOnce[dict]) -> None:
    """bergen, LQR + trim feedforward (5.6) on the mast anemometer, in the fan's gusts: the hold error within
    the BERGEN_FF_* bounds (vertically much better than feedback only, horizontally worse: docs/flight-tests.md)."""
    res = flights["bgff"]
    check_mission(res)
    err = hold_errors(res)
    print(f"bergen lqr + trim ff, gusts: {err}")
    assert res["summary"]["controller"] == "lqr, feedforward trim"
    assert err["xy_peak"] < BERGEN_FF_XY_PEAK and err["xy_rms"] < BERGEN_FF_XY_RMS, err
    assert err["z_peak"] < BERGEN_FF_Z_PEAK, err


STEADY_WIND = -6.0   # m/s north: a 6 m/s head wind from the north, inside the surrogate's fit range
BUMP_S = (1.0, 0.0)  # CTL_BUMP_S of the two in-flight switches: bumpless, and the plain switch


def _bergen_steady_scenario(tmp: Path) -> Path:
    """A uniform head wind, the mast anemometer between the fan's place and the helicopter, off the disc."""
    wind = f"""
[wind.steady]
velocity_ned = {{ value = [{STEADY_WIND}, 0.0, 0.0], unit = "m/s", source = "test: uniform head wind" }}
"""
    return _scenario(tmp / "bergen_steady.toml", "bergen", 300.0, wind + mast_anemometer((1.2, 0.9, -1.3)))


@pytest.mark.slow
@pytest.mark.process
@pytest.mark.parametrize("bump_s", BUMP_S)
def test_bergen_feedforward_switch_in_flight(flights: FlownAtOnce[dict], bump_s: float) -> None:
    """Uniform 6 m/s head wind, CTL_FF 1 -> 0 by PARAM_SET 15 s into the hold: bumpless (CTL_BUMP_S 1) the
    controls' 5-tick mean moves by < 25 % of u_ff = T(-6) - T(0), with CTL_BUMP_S 0 by about all of it; and
    the LQR's steady offset is smaller with the feedforward (Paper A's claim; docs/flight-tests.md)."""
    res = flights[f"bs{int(bump_s)}"]
    check_mission(res)
    assert res["summary"]["controller_switches"] == 1
    assert res["summary"]["controller"] == "lqr, feedforward off"
    sur = Surrogate.load(BERGEN_SURROGATE_FILE)
    uff = dict(zip(("collective", "lateral", "longitudinal", "tail"),
                   (a - b for a, b in zip(sur([STEADY_WIND]), sur([0.0])))))
    d, _ = _steps_across(res, ("collective", "lateral", "longitudinal", "tail"))
    print(f"bergen ff switch, bump {bump_s}: step {d}, u_ff {uff}")
    for n in ("collective", "tail"):
        if bump_s > 0.0:
            assert abs(d[n]) < 0.25 * abs(uff[n]), (n, d, uff)
        else:
            # The feedforward drops out: the step is -u_ff plus the loop's own motion in those ticks.
            # characterisation: measured up to 0.36 u_ff in the collective over 6 suite runs; 0.5 still
            # tells it from the bumpless case's < 0.25 u_ff.
            assert abs(d[n] + uff[n]) < 0.5 * abs(uff[n]), (n, d, uff)
    with_ff = hold_errors(res, 5.0, 9.0)
    without = hold_errors(res, 22.0, 9.0)
    print(f"with ff {with_ff}\nwithout {without}")
    assert abs(with_ff["mean_d"]) < 0.5 * abs(without["mean_d"]), (with_ff, without)
    assert abs(with_ff["mean_n"]) < abs(without["mean_n"]), (with_ff, without)
    assert with_ff["xy_peak"] < 0.5 and with_ff["z_peak"] < 0.2, with_ff


# The real-time flight's subject is the wall clock (an RC frame for every 20 ms grid point, no receiver
# failsafe, the bounds under timing jitter), so it holds RT_HOLD_S with one of GUSTS, not 30 s with three
# (30 s of wall time): the bounds are per gust (each gust leaves its steady offset, the largest error, until
# the fan stops; the helicopter is back before the next), one gust in 10 s keeps the lockstep hold's gusted
# fraction (12 s of 30 s) for the RMS, and the armed span (takeoff, the hold + RT_PAD_S, landing: ~20 s, ~1000
# grid points) leaves assert_frame_per_tick's 1 % slack at ~10 frames, so a 2 % miss rate still fails.
RT_HOLD_S = 10.0
RT_GUSTS = GUSTS[:1]
RT_PAD_S = 0.5    # held past RT_HOLD_S (no window reaches beyond it; the switch tests' does, they keep 2.5 s)


@pytest.mark.slow
@pytest.mark.process
@pytest.mark.realtime
def test_bergen_realtime_in_fan_gusts(tmp_path: Path) -> None:
    """bergen, LQR, in real time (RT_HOLD_S, RT_GUSTS): the lockstep bounds x 1.25 for timing jitter, an RC
    frame at (nearly) every 20 ms grid point, and the receiver never in failsafe while armed."""
    res = fly(tmp_path, "rt", "bergen", _bergen_gust_scenario(tmp_path), gusts=RT_GUSTS, clock="realtime",
              hold_s=RT_HOLD_S, hold_pad_s=RT_PAD_S)
    check_mission(res)
    err = hold_errors(res, span_s=RT_HOLD_S)
    assert err["span_s"] >= RT_HOLD_S - 0.05, err
    assert res["run"].groups["lab"]["fan1_actual"].max() > 0.8      # the gust blew during the hold
    s = res["summary"]
    print(f"bergen lqr, real time: {err}, misses {s['deadline_misses']}/{s['ticks']}")
    assert err["xy_peak"] < 1.25 * BERGEN_XY_PEAK and err["xy_rms"] < 1.25 * BERGEN_XY_RMS, err
    assert err["z_peak"] < 1.25 * BERGEN_Z_PEAK, err
    # Every 20 ms grid point answered (lateness under load is bench/autopilot.py's figure, not a test's).
    assert_frame_per_tick(res)
    rx = res["run"].groups["rx_out"]
    armed_t = [t.t_us for t in res["ticks"] if t.mode != "DISARMED"]
    fs_armed = [f for t, f in zip(rx["t_us"], rx["failsafe"]) if armed_t[0] <= t <= armed_t[-1]]
    print(f"bergen real time: armed {(armed_t[-1] - armed_t[0]) * 1e-6:.1f} s")
    assert max(fs_armed) == 0.0


# Stated bounds, simple in the sec. 10.4 exosystem force scaled by EXO_SCALE (|d| up to 29 N, 0.3 M g).
EXO_SCALE = 0.5
# characterisation: measured internal model 0.24-0.26 / 0.12-0.13 / 0.04-0.05 m over several runs
SIMPLE_XY_PEAK, SIMPLE_XY_RMS, SIMPLE_Z_PEAK = 0.4, 0.2, 0.1


def _simple_scenario(tmp: Path) -> Path:
    wind = f"""
[wind.exosystem]
scale = {{ value = {EXO_SCALE}, unit = "1", source = "half of sec. 10.4 (the full one slides the landed one)" }}
start = {{ value = 0.0, unit = "s", source = "test" }}
"""
    return _scenario(tmp / "simple_exo.toml", "simple", 300.0, wind)


@pytest.mark.slow
@pytest.mark.process
def test_simple_internal_model_holds_in_exosystem(flights: FlownAtOnce[dict]) -> None:
    """simple, internal model (CTL_FB 2, IM_GAIN 5, sec. 10.3) in the scaled exosystem force: the hold error
    within the SIMPLE_* bounds, and the force did push it."""
    res = flights["si"]
    check_mission(res)
    err = hold_errors(res)
    print(f"simple internal model: {err}")
    assert res["summary"]["controller"] == "internal-model, feedforward off"
    assert err["xy_peak"] < SIMPLE_XY_PEAK and err["xy_rms"] < SIMPLE_XY_RMS and err["z_peak"] < SIMPLE_Z_PEAK, err
    assert err["xy_peak"] > 0.05   # the force did push it


@pytest.mark.slow
@pytest.mark.process
def test_simple_pid_to_internal_model_in_flight(flights: FlownAtOnce[dict]) -> None:
    """simple, cascade PID switched to the internal model 5 s into the hold: across the switch each control's
    5-tick mean moves by no more than the 95th percentile of that statistic elsewhere in the hold (the
    controllers' own activity), the thrust by < 3 % of the weight; the hold stays within the simple bounds
    (x 1.25 horizontally, x 1.5 vertically for the switch transient)."""
    res = flights["sw"]
    check_mission(res)
    assert res["summary"]["controller_switches"] == 1
    assert res["summary"]["controller"].startswith("internal-model")
    d, p95 = _steps_across(res, ("T_M", "T_T", "a", "b"))
    print(f"simple pid -> im: step {d}, p95 elsewhere {p95}")
    for n in d:
        assert abs(d[n]) <= p95[n], (n, d, p95)
    assert abs(d["T_M"]) < 0.03 * 9.8 * 9.80665, d
    err = hold_errors(res)
    print(f"simple pid -> im: {err}")
    # characterisation: the fresh internal model's transient, measured peaks 0.25-0.38 m, 0.07-0.10 m.
    assert err["xy_peak"] < 1.25 * SIMPLE_XY_PEAK and err["xy_rms"] < SIMPLE_XY_RMS, err
    assert err["z_peak"] < 1.5 * SIMPLE_Z_PEAK, err


# Flapping command at its +-0.25 rad limit (limits.tilt_max) on at most this fraction of the HOLD ticks.
SAT_FRACTION_MAX = 0.02
STILL_FB = (1, 2)   # CTL_FB of the still-air flights: cascade PID, internal model


@pytest.mark.slow
@pytest.mark.process
@pytest.mark.parametrize("fb", STILL_FB)
def test_simple_flapping_does_not_chatter_in_still_air(flights: FlownAtOnce[dict], fb: int) -> None:
    """simple, each controller (CTL_FB 1 cascade PID, 2 internal model), still air: the flapping commands a, b
    sit at their +-0.25 rad limit on fewer than 2 % of the HOLD ticks (the attitude design for the lab wire,
    docs/flight-tests.md: with the direct-mode design they limit-cycle at ~10 Hz)."""
    res = flights[f"still{fb}"]
    check_mission(res)
    assert res["summary"]["controller"].startswith(("cascade-pid", "internal-model")[fb - 1])
    hold = [t for t in res["ticks"] if t.mode == "HOLD"]
    ab = np.array([[t.controls[2], t.controls[3]] for t in hold])
    limit = 0.25 - 1e-3   # one PWM microsecond of the +-0.25 rad over 1000-2000 us is 0.5 mrad
    frac = float(np.mean(np.any(np.abs(ab) >= limit, axis=1)))
    err = hold_errors(res)
    print(f"simple CTL_FB {fb}, still air: flapping at its limit on {100 * frac:.1f} % of {len(hold)} HOLD "
          f"ticks, |a|,|b| RMS {np.sqrt(np.mean(ab ** 2, axis=0))}, hold {err}")
    assert len(hold) > HOLD_S / TICK_S
    assert frac < SAT_FRACTION_MAX, (frac, err)
    # The commands are live (the fraction is not met by a controller that never moves them).
    assert np.abs(ab).max() > 1e-3, np.abs(ab).max()
    assert err["xy_peak"] < 0.1 and err["z_peak"] < SIMPLE_Z_PEAK, err
