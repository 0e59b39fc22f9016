"""The Bergen Industrial Twin model (sitl.dynamics.bergen, thesis ch. 5 / Paper E 9.15-9.25)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sitl.airframe import AIRFRAME_DIR, load_airframe
from sitl.config import ConfigError
from sitl.dynamics import rotor
from sitl.dynamics.base import N_RIGID, Env, G
from sitl.dynamics.bergen import EXTRA_STATE_NAMES, I_OMEGA, I_SERVO
from sitl.integrate import step
from sitl.trim import solve_trim
from windlink.frames import euler_from_quat, ned_to_body, tilt_angle

DT = 0.005
STILL = Env()


@pytest.fixture(scope="module")
def model():
    return load_airframe("bergen")


@pytest.fixture(scope="module")
def hover(model):
    return solve_trim(model)


def run(model, x, u, seconds, env=STILL, dt=DT):
    x = list(x)
    for i in range(round(seconds / dt)):
        x = step(model.rhs, i * dt, x, u, env, dt, model.state_names)
    return x


def test_airframe_header_and_layout(model):
    assert model.rate_hz == 200.0
    assert len(model.state_names) == len(model.state_units) == N_RIGID + len(EXTRA_STATE_NAMES) == 28
    assert model.control_names == ("collective", "lateral", "longitudinal", "tail")
    lims = dict(zip(model.control_names, model.control_limits))
    assert lims["collective"] == pytest.approx((math.radians(-12.5), math.radians(18.0)))
    assert lims["lateral"] == lims["longitudinal"] == pytest.approx((math.radians(-8), math.radians(8)))
    assert lims["tail"] == pytest.approx((math.radians(-20), math.radians(20)))
    x = model.initial_state((0.0, 0.0, -10.0), 0.0, landed=False)
    assert len(model.rhs(0.0, x, model.hover_controls_guess(), STILL)) == 28


def test_hover_trim(model, hover):
    o = hover.outputs
    assert hover.residual < 1e-8
    for v, (lo, hi) in zip(hover.u, model.control_limits):
        assert lo <= v <= hi
    w = model.mass * G
    assert o["weight_N"] == pytest.approx(w, rel=1e-12)
    # Main thrust carries weight plus download (fuselage in the downwash) to 2 %; the
    # rest is the tilt needed to balance the tail thrust (cos of ~4.5 deg).
    assert 0.0 < o["download_N"] < 0.05 * w
    assert o["thrust_main_N"] == pytest.approx(w + o["download_N"], rel=0.02)
    # Yaw: with the hub on the CoM vertical neither main-rotor in-plane force has a yaw
    # arm, the fuselage drag acts at the CoM and the engine reaction minus the tail
    # drive torque is Q_main in steady state, so l_t T_t = Q_main up to round-off.
    lt = -model.params.tail_rotor.hub_position[0]
    assert o["thrust_tail_N"] * lt == pytest.approx(o["torque_main_Nm"], rel=1e-9)
    # Momentum theory (9.24): the inflow state sits exactly on it, and in hover it is
    # the closed form vi = sqrt(T / (2 rho A)).
    area = math.pi * model.params.main_rotor.radius ** 2
    assert o["momentum_thrust_N"] == pytest.approx(o["thrust_main_N"], rel=1e-10)
    assert o["induced_velocity_m_s"] == pytest.approx(
        math.sqrt(o["thrust_main_N"] / (2 * 1.225 * area)), rel=1e-9)
    # Governor holds the reference rotor speed; servos sit at their commands.
    x = hover.state
    assert x[I_OMEGA] == pytest.approx(model.params.engine.rotor_speed_ref, abs=1e-9)
    for i, c in enumerate(hover.u):
        assert x[I_SERVO + 2 * i] == pytest.approx(c, abs=1e-10)
    # The tail rotor pushes left (clockwise main rotor), so the rotor leans right:
    # roll right by about atan(T_t / T).
    assert hover.roll == pytest.approx(math.atan2(o["thrust_tail_N"], o["thrust_main_N"]), abs=0.01)
    assert 0.04 < hover.controls["collective"] < 0.15
    assert 0.0 < o["throttle"] < 1.0


def test_tail_inflow_is_the_three_step_newton_of_the_rotor_module(model, hover):
    """The model's unrolled tail-rotor iteration equals rotor.newton_inflow (9.25)."""
    p = model.params
    tr = p.tail_rotor
    o = hover.outputs
    ut = o["tail_rotor_speed_rad_s"] * tr.radius
    kt = 0.5 * 1.225 * tr.lift_slope * tr.blades * tr.chord * tr.radius
    t0 = rotor.thrust(kt, ut, hover.controls["tail"], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    two_rho_a = 2 * 1.225 * math.pi * tr.radius ** 2
    vt = rotor.newton_inflow(t0, rotor.thrust_slope(kt, ut), two_rho_a, 0.0, 0.0, 3)
    assert o["induced_velocity_tail_m_s"] == pytest.approx(vt, rel=1e-12)
    assert rotor.momentum_residual(o["thrust_tail_N"], two_rho_a, 0.0, 0.0, vt) == pytest.approx(
        0.0, abs=1e-9 * o["thrust_tail_N"])


@pytest.mark.parametrize("d", [2.0, 5.0, 8.0])
def test_head_wind_hover_equals_still_air_forward_flight(model, d):
    """Paper A's principle: only the air-relative velocity matters."""
    in_wind = solve_trim(model, wind_ned=(-d, 0.0, 0.0))
    forward = solve_trim(model, speed=d)
    assert in_wind.residual < 1e-8 and forward.residual < 1e-8
    for a, b in zip(in_wind.u, forward.u):
        assert a == pytest.approx(b, abs=1e-6)
    assert in_wind.pitch == pytest.approx(forward.pitch, abs=1e-6)
    for a, b in zip(in_wind.state[N_RIGID:], forward.state[N_RIGID:]):
        assert a == pytest.approx(b, rel=1e-6, abs=1e-6)
    # Forward flight: nose down and forward cyclic grow with speed (flapback, drag).
    assert forward.pitch < 0.0 and forward.controls["longitudinal"] > 0.0


def test_cross_wind_equals_sideways_flight(model):
    d = 4.0
    in_wind = solve_trim(model, wind_ned=(0.0, -d, 0.0))
    sideways = solve_trim(model, speed=d, sideslip=math.pi / 2)
    for a, b in zip(in_wind.u, sideways.u):
        assert a == pytest.approx(b, abs=1e-6)


@pytest.mark.parametrize("cond", [dict(speed=3.0, flight_path=math.pi / 2),
                                  dict(speed=4.0, flight_path=-math.pi / 2),
                                  dict(speed=8.0), dict(speed=5.0, sideslip=1.0)])
def test_trimmed_inflow_satisfies_momentum_theory_at_the_hub(model, cond):
    """(9.24)-(9.25) checked from outside the model: hub air velocity from the trimmed
    attitude and velocity (ned_to_body + omega x r), thrust from the outputs."""
    r = solve_trim(model, **cond)
    assert r.residual < 1e-8
    x = r.state
    w = ned_to_body(x[6:10], x[3:6])
    p, q, rr = x[10], x[11], x[12]
    hx_, hy_, hz_ = model.params.main_rotor.hub_position
    wx = w[0] + q * hz_ - rr * hy_
    wy = w[1] + rr * hx_ - p * hz_
    wz = w[2] + p * hy_ - q * hx_
    two_rho_a = 2 * 1.225 * math.pi * model.params.main_rotor.radius ** 2
    vi = r.outputs["induced_velocity_m_s"]
    t = r.outputs["thrust_main_N"]
    assert rotor.momentum_thrust(two_rho_a, wx * wx + wy * wy, wz, vi) == pytest.approx(t, rel=1e-10)
    if cond.get("flight_path"):  # axial flight: the helicopter-branch closed form
        assert vi == pytest.approx(wz / 2 + math.sqrt(wz * wz / 4 + t / two_rho_a), rel=2e-3)


def test_forward_flight_bucket_and_climb_power(model, hover):
    """Power falls from hover into slow forward flight (translational lift) and rises in a climb."""
    p_hover = hover.outputs["power_main_W"]
    assert solve_trim(model, speed=8.0).outputs["power_main_W"] < p_hover
    climb = solve_trim(model, speed=2.0, flight_path=math.pi / 2)
    # A climb at Vc costs at least the work rate T Vc on top of hover (momentum theory).
    assert climb.outputs["power_main_W"] > p_hover + 0.5 * hover.outputs["thrust_main_N"] * 2.0


def test_trimmed_state_stays_trimmed_for_one_second(model, hover):
    x = run(model, hover.state, hover.u, 1.0)
    x0 = hover.state
    assert max(abs(a - b) for a, b in zip(x[3:6], x0[3:6])) < 1e-7     # m/s
    assert max(abs(a - b) for a, b in zip(x[6:13], x0[6:13])) < 1e-7   # quaternion, rad/s
    assert max(abs(a - b) for a, b in zip(x[N_RIGID:], x0[N_RIGID:])) < 1e-6
    assert max(abs(a - b) for a, b in zip(x[0:3], x0[0:3])) < 1e-7     # m


def test_forward_flight_trim_stays_trimmed(model):
    r = solve_trim(model, speed=6.0)
    x = run(model, r.state, r.u, 1.0)
    assert x[0] == pytest.approx(r.state[0] + 6.0, abs=1e-6)
    assert max(abs(a - b) for a, b in zip(x[3:], r.state[3:])) < 1e-6


def test_servo_is_second_order_with_unit_dc_gain(model, hover):
    """Collective servo step response against the closed form of s'' = wn^2 (u - s) - 2 zeta wn s'."""
    sv = model.params.servo
    wn, z = sv.natural_frequency, sv.damping_ratio
    du = math.radians(1.0)
    u = [hover.u[0] + du, *hover.u[1:]]
    dt = 0.001
    x = list(hover.state)
    wd = wn * math.sqrt(1 - z * z)
    for i in range(1, 151):
        x = step(model.rhs, (i - 1) * dt, x, u, STILL, dt)
        if i % 25 == 0:
            t = i * dt
            exact = du * (1 - math.exp(-z * wn * t) * (math.cos(wd * t) + z / math.sqrt(1 - z * z)
                                                          * math.sin(wd * t)))
            assert x[I_SERVO] - hover.u[0] == pytest.approx(exact, abs=1e-5 * du)
    x = run(model, x, u, 1.0)
    assert x[I_SERVO] == pytest.approx(u[0], abs=1e-6)


def test_commands_beyond_limits_saturate_at_servo_travel(model, hover):
    u = [1.0, -1.0, 1.0, -1.0]
    x = run(model, hover.state, u, 0.5)
    for i, (lo, hi) in enumerate(model.control_limits):
        target = hi if u[i] > 0 else lo
        assert x[I_SERVO + 2 * i] == pytest.approx(target, abs=1e-3)


def test_control_directions(model, hover):
    """Signs of Paper E (9.2, 9.15-9.16): +collective climbs, +longitudinal pitches nose
    down and accelerates forward, +lateral rolls left, +tail yaws right."""
    def after(i, delta, t=0.25):
        u = list(hover.u)
        u[i] += delta
        return run(model, hover.state, u, t)
    x = after(0, math.radians(1.0))
    assert x[5] < -0.1                                   # vd: climbing
    o0 = hover.outputs["thrust_main_N"]
    assert model.outputs(0.0, x, hover.u, STILL)["thrust_main_N"] > o0
    x = after(2, math.radians(1.0))
    assert x[11] < -0.05 and x[3] > 0.0                  # q < 0, vn > 0
    x = after(1, math.radians(1.0))
    assert x[10] < -0.05                                 # p < 0
    x = after(3, math.radians(1.0))
    assert x[12] > 0.05                                  # r > 0


def test_flybar_adds_pitch_damping():
    """A pitch-rate disturbance dies faster with the Bell-Hiller stabilizer bar than without."""
    def pitch_excursion(hiller):
        m = load_airframe("bergen", {"flybar.hiller_gain": hiller, "flybar.bell_gain": 1.0 - hiller})
        r = solve_trim(m)
        x = list(r.state)
        x[11] += 0.3
        peak = 0.0
        for i in range(60):
            x = step(m.rhs, i * DT, x, r.u, STILL, DT)
            peak = max(peak, abs(euler_from_quat(x[6:10])[1] - r.pitch))
        return peak, x[11]
    peak_fb, q_fb = pitch_excursion(0.8)
    peak_no, q_no = pitch_excursion(0.0)
    assert peak_fb < 0.7 * peak_no  # characterisation: measured 0.50
    assert q_fb < 0.0 < q_no  # with the flybar the rate is already reversed after 0.3 s


def test_governor_rejects_a_collective_step(model, hover):
    u = [hover.u[0] + math.radians(2.0), *hover.u[1:]]
    x = list(hover.state)
    droop = 0.0
    ref = model.params.engine.rotor_speed_ref
    for i in range(800):
        x = step(model.rhs, i * DT, x, u, STILL, DT)
        droop = max(droop, ref - x[I_OMEGA])
    assert droop > 0.05                                  # the load was felt
    assert x[I_OMEGA] == pytest.approx(ref, abs=0.02)    # integral action removed it


def test_spin_up_from_landed_then_lift_off(model, hover):
    x = model.initial_state((1.0, 2.0, 0.0), 0.3, landed=True)
    pd_rest = x[2]
    assert x[I_OMEGA] == 0.0
    u = [0.0, *hover.u[1:]]
    ref = model.params.engine.rotor_speed_ref
    x = list(x)
    for i in range(1200):  # 6 s: soft start, then the governor
        x = step(model.rhs, i * DT, x, u, STILL, DT)
        assert all(math.isfinite(v) for v in x)
        assert abs(x[2] - pd_rest) < 0.01                # stays on its skids
        assert tilt_angle(x[6:10]) < math.radians(2.0)
        o = model.outputs(0.0, x, u, STILL)
        assert o["throttle"] <= model.params.engine.spinup_throttle + 1e-12 or x[I_OMEGA] > 0.8 * ref
    assert x[I_OMEGA] == pytest.approx(ref, rel=0.005)
    assert abs(x[12]) < 0.1                              # skid friction holds the torque reaction
    u = [hover.u[0] + math.radians(2.0), *hover.u[1:]]
    x = run(model, x, u, 1.5)
    assert x[2] < pd_rest - 0.5                          # airborne
    assert tilt_angle(x[6:10]) < math.radians(10.0)


def test_thinner_air_needs_more_collective(model, hover):
    """Blade-element thrust scales with rho: at 2000 m (rho 1.007) hover needs more pitch."""
    import sitl.trim as trim_mod

    class ThinAir:
        def __init__(self, m):
            self._m = m

        def __getattr__(self, name):
            return getattr(self._m, name)

        def rhs(self, t, x, u, env):
            return self._m.rhs(t, x, u, Env(env.wind_ned, env.force_ned, 1.007))

        def outputs(self, t, x, u, env):
            return self._m.outputs(t, x, u, Env(env.wind_ned, env.force_ned, 1.007))

    thin = trim_mod.solve_trim(ThinAir(model))
    assert thin.controls["collective"] > hover.controls["collective"] + math.radians(0.3)
    area = math.pi * model.params.main_rotor.radius ** 2
    assert thin.outputs["induced_velocity_m_s"] == pytest.approx(
        math.sqrt(thin.outputs["thrust_main_N"] / (2 * 1.007 * area)), rel=1e-9)


def _write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = (AIRFRAME_DIR / "bergen.toml").read_text()
    assert old in text
    p = tmp_path / "bergen_bad.toml"
    p.write_text(text.replace(old, new, 1))
    return p


def test_bad_parameters_are_reported_with_file_key_and_range(tmp_path):
    p = _write_variant(tmp_path, "lift_slope = { value = 5.5,", "lift_slope = { value = 55.0,")
    with pytest.raises(ConfigError, match=r"bergen_bad\.toml: main_rotor\.lift_slope: value 55.*\[1, 7\]"):
        load_airframe(p)
    p = _write_variant(tmp_path, 'radius = { value = 0.8547, unit = "m"',
                       'radius = { value = 85.47, unit = "cm"')
    assert load_airframe(p).params.main_rotor.radius == pytest.approx(0.8547)  # cm converted
    p = _write_variant(tmp_path, "collective_range = { value = [-12.5, 18.0]",
                       "collective_range = { value = [18.0, -12.5]")
    with pytest.raises(ConfigError, match=r"servo\.collective_range: value \[.*lower limit must be below"):
        load_airframe(p)
    p = _write_variant(tmp_path, "hub_position = { value = [0.0, 0.0, -0.2592]",
                       "hub_position = { value = [0.0, 0.0, 0.2592]")
    with pytest.raises(ConfigError, match=r"main_rotor\.hub_position\[2\]: value 0\.2592 m.*above"):
        load_airframe(p)


def test_rhs_is_pure_floats(model, hover):
    """The right-hand side returns plain floats and leaves its input alone (its cost: bench/physics.py)."""
    x, u = hover.state, hover.u
    out = model.rhs(0.0, x, u, STILL)
    assert all(type(v) is float for v in out)
    assert list(x) == hover.state  # not mutated
