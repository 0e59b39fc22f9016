"""The autopilot process flies the real ``windhover sitl`` process through the wires only: arm, take off to
1 m, hold 30 s in the fan's gusts, land, disarm; the hold error (simulator truth against the autopilot's
reference) stays within the stated bounds (docs/flight-tests.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

from windlink.mavlink_link import mavlink as M

from support import assert_frame_per_tick, fly_mission, gust_events, gust_scenario, hold_errors
from support.flights_at_once import FlownAtOnce, selected

pytestmark = [pytest.mark.timeout(150), pytest.mark.process, pytest.mark.slow]

HOLD_S = 30.0
# Stated bounds for the corona PID cascade holding 1 m in the fan's gusts (docs/flight-tests.md).
# characterisation: measured in lockstep 0.45-0.50 / 0.25-0.28 / 0.26-0.50 m (horizontal peak, RMS, vertical peak)
BOUND_XY_PEAK, BOUND_XY_RMS, BOUND_Z_PEAK = 0.6, 0.35, 0.6
FB_RMS_LOCKSTEP = 0.275  # characterisation: measured lockstep feedback-only RMS, for the feedforward comparison

# The real-time mission's subject is the wall clock: an RC frame for (nearly) every 20 ms grid point, the
# receiver never in failsafe, and the stated bounds still met under real-time jitter. It flies RT_HOLD_S of
# hold, not the lockstep missions' 30 s (which cost 30 s of wall time here), with two of the fan's 4 s gusts
# commanded over the lab link 1 and 7 s into the hold. What each statistic needs:
# - assert_frame_per_tick allows 1 % of the armed span's grid points missing. Armed: takeoff ~4 s, the hold
#   RT_HOLD_S + RT_PAD_S, landing ~5 s: ~21 s, ~1000 grid points, 10 frames of slack, so a systematic 2 % miss
#   rate (20 +- 4.4 missing) still fails; and any receiver failsafe (a 0.5 s gap) fails outright.
# - the bounds are per gust: the largest error comes within the first 1-2 s of a gust and the helicopter is
#   back before the next, so two gusts (each on and off) show the peaks; 8 s gusted of 12 s keeps the lockstep
#   missions' gusted fraction (five gusts, 20 s of the 30 s hold) for the RMS.
RT_HOLD_S = 12.0
RT_GUSTS = ((1.0, 5.0), (7.0, 11.0))   # (on, off), seconds into the hold
RT_PAD_S = 0.5    # held past RT_HOLD_S (no window here reaches beyond it; the lockstep missions keep 2.5 s)


def _fly(tmp: Path, name: str, clock: str, params: dict[str, float] | None = None) -> dict:
    """The mission in the gusts of :func:`support.gust_scenario`, armed after 5 s of simulation so that the
    gust schedule (on the scenario's clock) lands in the hold."""
    res = fly_mission(tmp, name, gust_scenario(tmp / f"{name}.toml", duration=80.0), clock=clock, params=params,
                      arm_after_s=5.0, hold_s=HOLD_S)
    hb = res["heartbeat"]
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    return res


def _check_mission(res: dict, hold_s: float = HOLD_S) -> dict[str, float]:
    texts = res["texts"]
    order = ["mode: ARMED", "mode: TAKEOFF", "mode: HOLD", "mode: LAND", "touchdown", "mode: DISARMED"]
    idx = [next(i for i, t in enumerate(texts) if o in t) for o in order]
    assert idx == sorted(idx), texts
    err = hold_errors(res, span_s=hold_s)
    assert err["span_s"] >= hold_s - 0.05, err
    # Hold reference is 1 m above home (home = CoM on the skids).
    run = res["run"]
    tr = run.groups["truth"]
    assert tr["pd"][0] > -0.2  # started on the floor
    # The fan really blew during the hold: the lab log has the fan on for part of the hold.
    lab = run.groups["lab"]
    on = [k for k in lab if k.endswith("_on")][0]
    assert lab[on].max() == 1.0 and lab[on].min() == 0.0
    # Landed and disarmed: last truth sample at rest on the floor, motor command off.
    assert abs(tr["vd"][-1]) < 0.05 and tr["pd"][-1] > -0.2
    assert res["summary"]["mode"] == "DISARMED" and res["summary"]["arms"] == 1
    return err


# The two lockstep missions: flight -> (the test that judges it, the autopilot's parameters).
LOCKSTEP = {"lock": ("test_lockstep_mission_in_gusts", None),
            "ff": ("test_lockstep_mission_with_feedforward", {"CTL_FF": 2})}   # the inversion feedforward on


@pytest.fixture(scope="module")
def lockstep(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> FlownAtOnce[dict]:
    """The lockstep missions of the selected tests, flown at once (support/flights_at_once.py); the real-time
    mission flies after them, alone."""
    names = selected(request, {f: test for f, (test, _) in LOCKSTEP.items()})
    dirs = {f: tmp_path_factory.mktemp(f) for f in names}   # here: the factory is not thread-safe
    return FlownAtOnce({f: (lambda f=f: _fly(dirs[f], f, "lockstep", LOCKSTEP[f][1])) for f in names})


def test_lockstep_mission_in_gusts(lockstep: FlownAtOnce[dict]) -> None:
    res = lockstep["lock"]
    err = _check_mission(res)
    print(f"lockstep fb: {err}")
    assert err["xy_peak"] < BOUND_XY_PEAK and err["xy_rms"] < BOUND_XY_RMS and err["z_peak"] < BOUND_Z_PEAK, err
    # Lockstep: one RC frame per tick, no deadline bookkeeping, nothing rejected on the RC link.
    assert res["run"].summary["rejected"]["pwm_out_of_range"] == 0
    assert res["run"].summary["stale_acks"] == 0


def test_lockstep_mission_with_feedforward(lockstep: FlownAtOnce[dict]) -> None:
    res = lockstep["ff"]
    err = _check_mission(res)
    print(f"lockstep ff: {err}")
    assert "inversion" in res["summary"]["controller"]
    assert err["xy_peak"] < BOUND_XY_PEAK and err["xy_rms"] < BOUND_XY_RMS and err["z_peak"] < BOUND_Z_PEAK, err
    assert err["xy_rms"] < 1.1 * FB_RMS_LOCKSTEP, err


@pytest.mark.realtime
def test_realtime_mission_in_gusts(tmp_path: Path) -> None:
    """The mission in real time (RT_HOLD_S, RT_GUSTS): the lockstep bounds, a frame per grid point, no
    receiver failsafe while armed."""
    res = fly_mission(tmp_path, "rt", gust_scenario(tmp_path / "rt.toml", duration=80.0, gusts=()),
                      clock="realtime", events=gust_events(RT_GUSTS), hold_s=RT_HOLD_S, hold_pad_s=RT_PAD_S)
    hb = res["heartbeat"]
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    err = _check_mission(res, RT_HOLD_S)
    s = res["summary"]
    print(f"realtime fb: {err}, pose_to_rc {s['pose_to_rc_us']}, misses {s['deadline_misses']}/{s['ticks']}")
    assert err["xy_peak"] < BOUND_XY_PEAK and err["xy_rms"] < BOUND_XY_RMS and err["z_peak"] < BOUND_Z_PEAK, err
    # Real time: the receiver never went to failsafe while armed.
    # Every 20 ms grid point answered (lateness under load is bench/autopilot.py's figure, not a test's).
    assert_frame_per_tick(res)
    rx = res["run"].groups["rx_out"]
    armed_t = [t.t_us for t in res["ticks"] if t.mode not in ("DISARMED",)]
    fs_armed = [f for t, f in zip(rx["t_us"], rx["failsafe"]) if armed_t[0] <= t <= armed_t[-1]]
    print(f"realtime fb: armed {(armed_t[-1] - armed_t[0]) * 1e-6:.1f} s, {(armed_t[-1] - armed_t[0]) // 20_000 + 1} "
          f"grid points")
    assert max(fs_armed) == 0.0
