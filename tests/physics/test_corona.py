"""The Corona of Paper E (sitl/dynamics/corona.py, sitl/airframes/corona.toml).

Checks against closed forms of the thesis equations (momentum inflow 9.24-9.25,
blow-back 9.15-9.16), conservation laws (energy through the drive, angular
momentum of body plus rotor), the wind/flight equivalence of trim, the control
signs, and a take-off/hover/landing with a small test-local stabiliser.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from scipy import optimize

from sitl.airframe import AIRFRAME_DIR, load_airframe
from sitl.config import ConfigError
from sitl.crash import check_crash
from sitl.dynamics.base import N_RIGID, Env
from sitl.dynamics.blade_element import N_RADIAL
from sitl.dynamics.corona import I_INFLOW, hover_estimate, solve_inflow
from sitl.integrate import step
from sitl.trim import solve_trim
from windlink.frames import body_to_ned, euler_from_quat


@pytest.fixture(scope="module")
def model():
    return load_airframe("corona")


@pytest.fixture(scope="module")
def hover(model):
    return solve_trim(model)


def _simulate(model, x, u, seconds, env=None):
    env = env if env is not None else Env()
    dt = 1.0 / model.rate_hz
    t = 0.0
    for _ in range(round(seconds / dt)):
        x = step(model.rhs, t, x, u, env, dt, model.state_names)
        t += dt
    return x


# ---------------------------------------------------------------- parameters and layout


def test_layout_and_contract(model):
    x = model.initial_state()
    assert len(x) == len(model.state_names) == len(model.state_units) == N_RIGID + 12 + N_RADIAL   # + annulus inflows
    assert model.control_names == ("throttle", "lateral", "longitudinal", "tail")
    assert len(model.control_units) == len(model.control_limits) == 4
    assert model.control_limits[0] == (0.0, 1.0)
    assert model.rate_hz == 200.0
    assert model.mass == pytest.approx(1.0)
    xd = model.rhs(0.0, x, [0.0, 0.0, 0.0, 0.0], Env())
    assert len(xd) == len(x) and all(isinstance(v, float) for v in xd)


def test_bad_parameter_is_named(tmp_path: Path):
    text = (AIRFRAME_DIR / "corona.toml").read_text()
    bad = text.replace('pitch = { value = 6.0, unit = "deg"', 'pitch = { value = 30.0, unit = "deg"')
    assert bad != text
    path = tmp_path / "corona_bad.toml"
    path.write_text(bad)
    with pytest.raises(ConfigError) as exc:
        load_airframe(path)
    msg = str(exc.value)
    assert "corona_bad.toml" in msg and "main_rotor.pitch" in msg and "0.35" in msg
    wrong_unit = text.replace('supply_voltage = { value = 12.0, unit = "V"',
                              'supply_voltage = { value = 12.0, unit = "A"')
    path.write_text(wrong_unit)
    with pytest.raises(ConfigError, match="drive.supply_voltage"):
        load_airframe(path)


# ---------------------------------------------------------------- momentum inflow (9.24)-(9.25)


def test_inflow_closed_forms():
    two_rho_a, kb, t0 = 1.117, 3.19, 19.4
    # Hover: 2 rho A v^2 + kb v - t0 = 0.
    v = solve_inflow(t0, kb, two_rho_a, 0.0, 0.0)
    assert v == pytest.approx((-kb + math.sqrt(kb * kb + 4 * two_rho_a * t0)) / (2 * two_rho_a), rel=1e-12)
    # Axial climb at 2 m/s (wz = -2): 2 rho A v (v + 2) + kb v - t0 = 0.
    b = kb + 2.0 * two_rho_a
    v = solve_inflow(t0, kb, two_rho_a, 0.0, -2.0)
    assert v == pytest.approx((-b + math.sqrt(b * b + 4 * two_rho_a * t0)) / (2 * two_rho_a), rel=1e-12)
    # Pure momentum theory (kb = 0) in hover: v = sqrt(T / (2 rho A)).
    assert solve_inflow(t0, 0.0, two_rho_a, 0.0, 0.0) == pytest.approx(math.sqrt(t0 / two_rho_a), rel=1e-12)


@pytest.mark.parametrize("vh,wz", [(1.0, 0.0), (5.0, -0.5), (12.0, 0.3), (0.5, 1.0), (0.0, 0.8), (3.0, 4.0)])
def test_inflow_against_brent(vh, wz):
    """Forward flight and descent: the root agrees with an independent bracketing solver."""
    two_rho_a, kb, t0 = 1.117, 3.19, 19.4

    def f(v):
        return two_rho_a * v * math.sqrt(vh * vh + (wz - v) ** 2) + kb * v - t0

    v = solve_inflow(t0, kb, two_rho_a, vh * vh, wz)
    assert abs(f(v)) < 1e-9 * t0
    if wz <= 0.0:  # a unique root outside the vortex-ring region
        ref = optimize.brentq(f, 0.0, 50.0, xtol=1e-15)
        assert v == pytest.approx(ref, rel=1e-10)
    # Negative thrust is the mirror image (v, wz) -> (-v, -wz).
    assert solve_inflow(-t0, kb, two_rho_a, vh * vh, -wz) == pytest.approx(-v, rel=1e-12)


# ---------------------------------------------------------------- hover trim


def test_hover_trim(model, hover):
    out = hover.outputs
    assert hover.residual < 1e-8
    w = model.mass * 9.80665
    assert out["weight_N"] == pytest.approx(w)
    assert abs(out["thrust_main_N"] - w) < 0.02 * w
    for v, (lo, hi), name in zip(hover.u, model.control_limits, model.control_names):
        assert lo <= v <= hi, name
    # Tail balances the main rotor torque about z (hub on the shaft axis: Q = l_t T_t).
    tr = model.params.tail_rotor
    assert out["thrust_tail_N"] > 0.0
    assert out["thrust_tail_N"] * tr.arm == pytest.approx(out["torque_main_Nm"], rel=1e-9)
    # The plant's inflow is annulus momentum with Prandtl's tip loss (sitl/dynamics/blade_element.py), not
    # the uniform momentum of (9.24): in trim its states satisfy dT = 4 pi rho F r v^2 dr per annulus, so the
    # thrust is their sum (an independent quadrature of the inflow states) ...
    r = model.params.main_rotor.radius
    area = math.pi * r * r
    grid = model._grid
    v = hover.state[I_INFLOW:I_INFLOW + N_RADIAL]
    t_ann = sum(4 * math.pi * 1.225 * f * ri * vv * vv * wi for f, ri, vv, wi in zip(grid.tip_loss, grid.r, v, grid.w))
    assert out["thrust_main_N"] == pytest.approx(t_ann, rel=1e-9)
    # ... and the induced power sum dT v is above the ideal T^1.5 / sqrt(2 rho A) of uniform inflow
    # (for a given thrust uniform inflow minimises induced power; non-uniform inflow and tip loss add).
    p_ind = sum(4 * math.pi * 1.225 * f * ri * vv ** 3 * wi for f, ri, vv, wi in zip(grid.tip_loss, grid.r, v, grid.w))
    p_ideal = out["thrust_main_N"] ** 1.5 / math.sqrt(2 * 1.225 * area)
    assert p_ind > p_ideal
    # Vertical balance: thrust (along the TPP, tilted by the lateral flapping and the
    # roll) carries the weight plus the fuselage download 1/2 rho S_z v_i^2.
    download = 0.5 * 1.225 * model.params.fuselage.area_z * out["induced_velocity_m_s"] ** 2
    assert out["fuselage_drag_z_N"] == pytest.approx(download, rel=1e-9)
    bl = out["flap_lat_rad"]
    t_main = out["thrust_main_N"]
    # The quadrature's hub force (thrust -F_z and the in-plane forces of the tilted disc) plus tail and download.
    f_body = (out["force_main_x_N"], out["force_main_y_N"] + out["thrust_tail_N"], -t_main + download)
    f_ned = body_to_ned(hover.state[6:10], f_body)
    assert f_ned[2] + w == pytest.approx(0.0, abs=1e-9)
    assert abs(f_ned[0]) < 1e-9 and abs(f_ned[1]) < 1e-9
    # Roll of the hover: the body hangs so that the tail thrust is carried by the tilted
    # disc; sin(roll + flap) ~ -T_t / T.
    assert math.sin(hover.roll + bl) == pytest.approx(-out["thrust_tail_N"] / t_main, rel=0.02)
    # The closed-form hover (uniform inflow, no download, no tilt) is near. Characterisation, re-measured when
    # the plant got its blade-element quadrature: tip loss, root cut-out, the drag polar and the non-uniform
    # inflow put the plant's torque 11 % above the closed form's (rotor speed +0.8 %, tail pitch +6.6 %,
    # throttle +2.9 %; they were within 2-3 % of an identical model before).
    est = hover_estimate(model.params)
    assert out["rotor_speed_rad_s"] == pytest.approx(est.omega, rel=0.02)
    assert out["torque_main_Nm"] > est.torque_main       # losses the closed form lacks only add torque
    assert hover.controls["tail"] == pytest.approx(est.tail_pitch, rel=0.10)
    assert hover.controls["throttle"] == pytest.approx(est.throttle, rel=0.05)
    # Hover at a sensible throttle and head speed for the class.
    assert 0.5 < hover.controls["throttle"] < 0.85
    assert 1800 < out["rotor_speed_rpm"] < 2600


def test_drive_energy_balance(model, hover):
    """Supply power = copper loss + back-EMF power; shaft power = rotor power (steady)."""
    out = hover.outputs
    dr = model.params.drive
    cur, om = out["motor_current_A"], out["rotor_speed_rad_s"]
    rtot = dr.motor_resistance + dr.wire_resistance
    emf_power = dr.back_emf * dr.gear_ratio * om * cur
    assert out["supply_power_W"] == pytest.approx(cur * cur * rtot + emf_power, rel=1e-12)
    rotor_power = (out["torque_main_Nm"] + model.params.tail_rotor.gear_ratio * out["torque_tail_Nm"]) * om
    assert out["shaft_power_W"] == pytest.approx(rotor_power, rel=1e-9)
    # Induced power of the main rotor is T v_i (hover, ideal), less than its total power.
    assert out["thrust_main_N"] * out["induced_velocity_m_s"] < out["torque_main_Nm"] * om


# ---------------------------------------------------------------- wind = flight


@pytest.mark.parametrize("d", [2.0, 5.0, 8.0])
def test_head_wind_equals_forward_flight(model, d):
    wind = solve_trim(model, wind_ned=(-d, 0.0, 0.0))
    fwd = solve_trim(model, speed=d)
    assert wind.residual < 1e-8 and fwd.residual < 1e-8
    for a, b in zip(wind.u, fwd.u):
        assert abs(a - b) < 1e-6
    assert abs(wind.roll - fwd.roll) < 1e-6 and abs(wind.pitch - fwd.pitch) < 1e-6
    for a, b in zip(wind.state[N_RIGID:], fwd.state[N_RIGID:]):
        assert abs(a - b) < 1e-6 * max(1.0, abs(b))
    # Forward flight: nose down, forward cyclic growing with speed, cyclic within limits.
    assert fwd.pitch < 0.0 and fwd.controls["longitudinal"] > 0.0
    assert abs(fwd.controls["longitudinal"]) < model.params.main_rotor.cyclic_limit


def test_cross_wind_equals_sideways_flight(model):
    d = 5.0
    wind = solve_trim(model, wind_ned=(0.0, -d, 0.0))
    side = solve_trim(model, speed=d, sideslip=math.pi / 2)
    for a, b in zip(wind.u, side.u):
        assert abs(a - b) < 1e-6


def test_blow_back_tilts_the_disc_away_from_the_flow(model):
    """Blow-back: in forward flight the TPP tilts back from the blade cyclic, by about the closed form of
    (9.15)-(9.16), 2 (4/3 theta_col + theta_t + lambda) mu. The plant's multiblade TPP is driven by the
    quadrature's flap moments (tip loss, cut-out, Drees' inflow gradient, hub spring), so only the sign and
    the order of magnitude are the closed form's: characterisation, ratio 0.5-1.5 measured 0.9 at 6 m/s.
    The limit in which the two must agree is tests/physics/test_corona_blade_element.py."""
    mr = model.params.main_rotor
    tr = solve_trim(model, speed=6.0, sideslip=0.0)
    out = tr.outputs
    k = 2.0 * (4.0 / 3.0 * mr.pitch + mr.twist + out["inflow_ratio"])
    blow = out["flap_lon_rad"] - out["blade_cyclic_lon_rad"]
    assert blow < 0.0
    assert 0.5 < blow / (-k * out["advance_ratio_x"]) < 1.5


# ---------------------------------------------------------------- control response


def test_throttle_climbs_and_descends(model, hover):
    up = list(hover.u)
    up[0] += 0.05
    x = _simulate(model, list(hover.state), up, 1.5)
    assert x[5] < -0.2 and x[2] < hover.state[2] - 0.1      # climbing
    assert x[14] > hover.state[14] + 5.0                     # through rotor speed (9.38)
    down = list(hover.u)
    down[0] -= 0.05
    x = _simulate(model, list(hover.state), down, 1.5)
    assert x[5] > 0.2 and x[14] < hover.state[14] - 5.0


@pytest.mark.parametrize("axis,sign", [(1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)])
def test_cyclic_directions(model, hover, axis, sign):
    """lateral > 0: roll right and move east; longitudinal > 0: nose down and move north."""
    u = list(hover.u)
    u[axis] += sign * 0.02
    x = _simulate(model, list(hover.state), u, 0.8)
    roll, pitch, _ = euler_from_quat(x[6:10])
    if axis == 1:
        assert sign * (roll - hover.roll) > math.radians(4.0)
        assert sign * x[4] > 0.2
        assert abs(x[3]) < 0.25 * abs(x[4])
    else:
        assert sign * (pitch - hover.pitch) < -math.radians(4.0)
        assert sign * x[3] > 0.2
        assert abs(x[4]) < 0.25 * abs(x[3])


def test_tail_pitch_yaws_left(model, hover):
    u = list(hover.u)
    u[3] += 0.02
    x = _simulate(model, list(hover.state), u, 0.5)
    assert x[12] < -0.5                                      # nose left (FRD r < 0)


# ---------------------------------------------------------------- conservation


def test_spin_up_angular_momentum():
    """In near vacuum (no aerodynamics) the motor spins the rotor up and the body yaws the
    other way: J_zz r - J_main Omega stays zero (rotor turns anticlockwise seen from above)."""
    m = load_airframe("corona")
    env = Env(rho=1e-9)
    x = m.initial_state((0.0, 0.0, -50.0), 0.0, False)
    x[N_RIGID:] = [0.0] * (len(x) - N_RIGID)  # motor off, servos and discs centred
    x = _simulate(m, x, [1.0, 0.0, 0.0, 0.0], 0.5, env)
    mr, fb = m.params.main_rotor, m.params.flybar
    j_main = mr.blades * mr.blade_inertia + fb.inertia
    assert x[14] > 100.0
    assert m.params.body.jzz * x[12] == pytest.approx(j_main * x[14], rel=1e-6)


def test_spin_down_closed_form():
    """Motor off, no air: only the viscous motor loss, Omega(t) = Omega0 exp(-n^2 b t / J_eff)."""
    m = load_airframe("corona")
    p = m.params
    env = Env(rho=1e-9)
    x = m.initial_state((0.0, 0.0, -50.0), 0.0, False)
    om0 = x[14]
    x[13] = 0.0
    x = _simulate(m, x, [0.0, 0.0, 0.0, 0.0], 2.0, env)
    dr, mr, tr = p.drive, p.main_rotor, p.tail_rotor
    j_eff = (mr.blades * mr.blade_inertia + p.flybar.inertia + dr.motor_inertia * dr.gear_ratio ** 2
             + tr.inertia * tr.gear_ratio ** 2)
    expected = om0 * math.exp(-dr.gear_ratio ** 2 * dr.friction * 2.0 / j_eff)
    assert x[14] == pytest.approx(expected, rel=1e-6)


# ---------------------------------------------------------------- ground, take-off, landing


def test_landed_state_is_static(model):
    x = model.initial_state((1.0, 2.0, 0.0), 0.3, True)
    xd = model.rhs(0.0, x, [0.0, 0.0, 0.0, 0.0], Env())
    assert max(abs(v) for v in xd[3:6]) < 1e-9
    assert max(abs(v) for v in xd[10:13]) < 1e-9
    assert max(abs(v) for v in xd[N_RIGID:]) == 0.0
    # A 3 m/s wind on the parked helicopter: the skids hold it (the regularised Coulomb
    # friction of rigid_body lets it creep at 0.05 m/s x drag / (mu N) ~ 1 mm/s).
    x = _simulate(model, x, [0.0, 0.0, 0.0, 0.0], 1.0, Env(wind_ned=(3.0, 0.0, 0.0)))
    assert abs(x[0] - 1.0) < 3e-3 and abs(x[1] - 2.0) < 3e-3 and x[14] == 0.0


def _skid_depth(model, x):
    return max(x[2] + body_to_ned(x[6:10], s)[2] for s in model.skids)


def test_takeoff_hover_land(model, hover):
    """Spin up on the skids, climb to 1 m, hover, descend at 0.3 m/s, touch down, motor off."""
    h = model.hover
    # The proportional height loop holds 1 m only about its throttle offset: the trimmed hover's throttle
    # (the closed-form estimate is 0.024 low since the tail got its quadrature: 0.24 m of droop).
    thr_hover = hover.controls["throttle"]
    x = model.initial_state((0.0, 0.0, 0.0), 0.0, True)
    dt = 1.0 / model.rate_hz
    env = Env()
    t, max_alt, airborne, touchdown, touch_speed = 0.0, 0.0, False, None, None
    ground = model.params.ground
    while t < 14.0:
        roll, pitch, yaw = euler_from_quat(x[6:10])
        alt = -_skid_depth(model, x)
        if t < 2.0:
            thr, href, vref = h.throttle * t / 2.0, 0.0, 0.0
        else:
            href, vref = (0.5 * (t - 2.0), 0.5) if t < 4.0 else ((1.0, 0.0) if t < 7.0 else
                                                                  (1.0 - 0.3 * (t - 7.0), -0.3))
            thr = thr_hover + (2.0 * (href - alt) + 3.0 * (vref + x[5])) / 20.0
        if touchdown is not None and t > touchdown + 0.5:
            thr = 0.0
        phi_ref = -0.075 + (-0.3 * x[4] - 0.2 * x[1]) / 9.8
        th_ref = -(-0.3 * x[3] - 0.2 * x[0]) / 9.8
        u = [min(1.0, max(0.0, thr)),
             h.lateral + 0.3 * (phi_ref - roll) - 0.03 * x[10],
             -0.3 * (th_ref - pitch) + 0.03 * x[11],
             h.tail_pitch * min(1.0, t / 2.0) + 0.1 * yaw + 0.03 * x[12]]
        x = step(model.rhs, t, x, u, env, dt, model.state_names)
        t += dt
        assert check_crash(t, x, ground, model.skids) is None
        alt = -_skid_depth(model, x)
        max_alt = max(max_alt, alt)
        airborne = airborne or alt > 0.1
        if airborne and touchdown is None and alt <= 0.0:
            touchdown, touch_speed = t, x[5]
    assert max_alt > 0.8
    assert touchdown is not None and 9.0 < touchdown < 12.5
    assert 0.0 < touch_speed < ground.crash_speed
    # On the ground, at rest, upright, rotor spinning down.
    roll, pitch, _ = euler_from_quat(x[6:10])
    assert abs(x[5]) < 0.01 and math.hypot(x[3], x[4]) < 0.05
    assert abs(roll) < 0.1 and abs(pitch) < 0.1
    assert x[14] < 0.8 * h.omega


# ---------------------------------------------------------------- performance



def test_performance_numbers_are_what_they_claim(model):
    """windhover.experiments.corona_performance (docs/airframes/corona.md "Numbers"): the static thrust is a
    full-throttle equilibrium (supply power = V_s i at duty 1, rotor speed above hover) above the weight; the
    documented 3.76 m/s climb limit is where the throttle saturates (3.70 m/s trims near full throttle,
    3.85 m/s has no trim)."""
    from sitl.trim import TrimError
    from windhover.experiments import corona_performance as CP

    st = CP.static_thrust(model, seconds=1.5)     # 4 rotor-speed time constants (0.35 s)
    # A plausibility range for a model helicopter of this class, not the measured 1.62 (docs/airframes/corona.md);
    # the exact properties are the ones below (an equilibrium at full throttle above the weight).
    assert 1.3 < st["thrust_over_weight"] < 2.0
    assert st["supply_power_W"] == pytest.approx(model.params.drive.supply_voltage * st["current_A"], rel=1e-3)
    assert st["rotor_speed_rad_s"] > model.hover.omega
    assert solve_trim(model, speed=3.70, flight_path=math.pi / 2).u[0] > 0.98
    with pytest.raises(TrimError):
        solve_trim(model, speed=3.85, flight_path=math.pi / 2)
