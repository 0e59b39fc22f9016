"""The simulated Corona's tail rotor (sitl/dynamics/corona.py on sitl/dynamics/blade_element.py) against
independent results: Leishman's annulus closed forms, the quadrature's symmetries, the momentum balance, and
the closed forms the autopilot keeps (rotor_model), from which it must differ by a bounded model error.

The tail is the main rotor's quadrature in the tail's shaft frame (x_t, y_t, z_t) = (x, z, -y) of the body,
with a rigid hub and the annulus inflow at its momentum equilibrium (make_quasi_steady_inflow): its dynamic
inflow (about 600 1/s) is faster than the 200 Hz step.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.control import rotor_model as RM
from sitl.airframe import load_airframe
from sitl.dynamics import blade_element as BE
from sitl.dynamics.base import Env
from sitl.trim import solve_trim

RHO = 1.225


@pytest.fixture(scope="module")
def model():
    return load_airframe("corona")


@pytest.fixture(scope="module")
def hover(model):
    return solve_trim(model)


def _tail(model, tip_loss=None):
    tr = model.params.tail_rotor
    g = BE.RotorGeometry(tr.radius, tr.chord, tr.blades, tr.lift_slope, tr.cd0, tr.cd2, tr.stall_angle,
                         tr.root_cutout, 0.0, 0.0)
    grid = BE.make_grid(g, 0.08)
    if tip_loss is not None:
        grid = dataclasses.replace(grid, tip_loss=np.full(grid.r.size, tip_loss))
    return g, grid


def _outputs(model, hover, vel_body=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), tail=None):
    """The plant's diagnostics at the hover trim state with a level body moving at ``vel_body`` (still air)."""
    x = list(hover.state)
    x[3:6] = vel_body
    x[6:10] = [1.0, 0.0, 0.0, 0.0]
    x[10:13] = rates
    x[19] = hover.u[3] if tail is None else tail      # the tail servo (blade pitch) at its command
    return model.outputs(0.0, x, hover.u, Env())


@pytest.mark.parametrize("climb", [0.0, 3.0])
def test_quasi_steady_inflow_is_leishmans_annulus_closed_form(model, climb):
    """Axial flow, linear lift: per annulus v(r) solves sigma a/2 (theta r^2 - lambda r) = 4 F lambda
    (lambda - lambda_c) r (Leishman, Principles of Helicopter Aerodynamics, 3.131):
    lambda = sqrt((s/(16F) - l_c/2)^2 + s theta r/(8F)) - (s/(16F) - l_c/2), s = sigma a, with the grid's own
    tip-loss factors."""
    g, grid = _tail(model)
    inflow = BE.make_quasi_steady_inflow(g, grid, iterations=2)
    om, theta = 1068.0, math.radians(12.0)
    tip = om * g.radius
    v = inflow(RHO, om, theta, 0.0, 0.0, -climb, 0.0, 0.0, 0.0)     # shaft +z is against the thrust: climb < 0
    sigma_a = g.blades * g.chord / (math.pi * g.radius) * g.lift_slope
    lam_c = climb / tip
    for vi, r, f in zip(v, grid.r, grid.tip_loss):
        half = sigma_a / (16.0 * f) - lam_c / 2.0
        lam = math.sqrt(half * half + sigma_a * theta * (r / g.radius) / (8.0 * f)) - half
        assert vi == pytest.approx((lam - lam_c) * tip, rel=1e-10)


def test_quasi_steady_inflow_converges_in_edgewise_flow(model):
    """Two Newton steps from the axial closed form (what the plant runs) against the converged root: the
    annulus balance holds to 1e-4 up to the model-error table's 12 m/s; negative pitch is the mirror image."""
    g, grid = _tail(model)
    two, many = (BE.make_quasi_steady_inflow(g, grid, iterations=n) for n in (2, 30))
    for ux, uy, uz, th in [(12.0, 0.0, 0.0, 0.2), (8.0, 3.0, -2.0, 0.2), (4.0, -2.0, 1.5, 0.15)]:
        a, b = two(RHO, 1068.0, th, ux, uy, uz, 0.0, 0.0, 0.0), many(RHO, 1068.0, th, ux, uy, uz, 0.0, 0.0, 0.0)
        assert np.max(np.abs(a - b)) < 1e-4 * np.max(np.abs(b))
        mirror = two(RHO, 1068.0, -th, ux, uy, -uz, 0.0, 0.0, 0.0)
        np.testing.assert_allclose(mirror, -a, rtol=1e-12)


def test_zero_pitch_in_still_air_gives_only_profile_torque(model, hover):
    """Zero pitch, no air speed, no rates: no thrust, no in-plane force, no hub moment (symmetric aerofoil,
    zero inflow); the torque is the profile drag's closed form b rho c C_d0 Omega^2 (R^4 - r0^4)/8."""
    o = _outputs(model, hover, tail=0.0)
    assert o["induced_velocity_tail_m_s"] == 0.0
    for k in ("thrust_tail_N", "force_tail_x_N", "force_tail_z_N", "moment_tail_hub_x_Nm", "moment_tail_hub_z_Nm"):
        assert abs(o[k]) < 1e-12, k
    tr = model.params.tail_rotor
    om = o["tail_rotor_speed_rad_s"]
    r0 = tr.root_cutout * tr.radius
    q = tr.blades * RHO * tr.chord * tr.cd0 * om * om * (tr.radius ** 4 - r0 ** 4) / 8.0
    assert o["torque_tail_Nm"] == pytest.approx(q, rel=1e-12)


def test_edgewise_flow_turned_in_the_disc_plane_turns_the_loads(model, hover):
    """A flow of 6 m/s along the body x (a head wind) and the same along the body z (the tail's other in-plane
    axis) are the same edgewise flight of the tail turned by 90 deg in its disc: same thrust and torque, the
    in-plane force and the hub moment turned (tail frame (x, y) -> (-y, x), body y_t = z)."""
    a = _outputs(model, hover, vel_body=(6.0, 0.0, 0.0))
    b = _outputs(model, hover, vel_body=(0.0, 0.0, 6.0))
    assert b["thrust_tail_N"] == pytest.approx(a["thrust_tail_N"], rel=1e-12)
    assert b["torque_tail_Nm"] == pytest.approx(a["torque_tail_Nm"], rel=1e-12)
    assert (b["force_tail_x_N"], b["force_tail_z_N"]) == pytest.approx(
        (-a["force_tail_z_N"], a["force_tail_x_N"]), rel=1e-9, abs=1e-13)
    assert (b["moment_tail_hub_x_Nm"], b["moment_tail_hub_z_Nm"]) == pytest.approx(
        (-a["moment_tail_hub_z_Nm"], a["moment_tail_hub_x_Nm"]), rel=1e-9, abs=1e-13)
    # The edgewise flow reaches the rigid hub as a moment and as an in-plane force (not zero: a property
    # the closed forms do not have).
    assert abs(a["moment_tail_hub_x_Nm"]) + abs(a["moment_tail_hub_z_Nm"]) > 1e-4
    assert abs(a["force_tail_x_N"]) > 1e-3


def test_hover_thrust_is_below_the_closed_form_and_momentum_holds(model, hover):
    """Hover trim: the quadrature's tail thrust against (9.23)-(9.25) for the tail at the same pitch and speed.
    Tip loss and the root cut-out only take thrust away, so the plant is below the closed form; 2-6 % is a
    characterisation (3.5 % measured, docs/airframes/corona.md). The induced power sum dT v of the annuli is
    above the ideal T^1.5 / sqrt(2 rho A) (uniform inflow is the minimum), and the annulus momentum balance
    holds at the inflow the plant uses within 1 % of the thrust (the linear-lift balance against the full
    quadrature's annulus thrust: exact angles and the drag polar differ by that much; measured 0.8 %)."""
    o = hover.outputs
    tr, nom = model.params.tail_rotor, RM.RotorNominal(
        model.params.tail_rotor.radius, model.params.tail_rotor.chord, model.params.tail_rotor.blades,
        model.params.tail_rotor.lift_slope, model.params.tail_rotor.cd0, 0.0, 0.0)
    om = o["tail_rotor_speed_rad_s"]
    closed = RM.rotor(nom, RHO, om, hover.u[3], 0.0, 0.0, 0.0, 0.0, 0.0)
    ratio = o["thrust_tail_N"] / closed.thrust
    assert 0.94 < ratio < 0.98
    assert o["induced_velocity_tail_m_s"] > closed.vi       # less area carries the thrust
    g, grid = _tail(model)
    grid = BE.make_grid(g, math.sqrt(model.hover.thrust_tail / (2 * RHO * math.pi * tr.radius ** 2))
                        / (tr.gear_ratio * model.hover.omega * tr.radius))
    v = BE.make_quasi_steady_inflow(g, grid, 2)(RHO, om, hover.u[3], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    loads = BE.make_rotor(g, grid, rigid=True)(RHO, om, hover.u[3], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                0.0, v)
    assert -loads[2] == pytest.approx(o["thrust_tail_N"], rel=1e-12)    # the plant's own tail, rebuilt
    momentum = 4.0 * math.pi * RHO * grid.tip_loss * grid.r * v * v
    assert float(np.max(np.abs(loads[6] - momentum) @ grid.w)) < 0.01 * o["thrust_tail_N"]
    p_ind = float((4.0 * math.pi * RHO * grid.tip_loss * grid.r * v ** 3) @ grid.w)
    assert p_ind > o["thrust_tail_N"] ** 1.5 / math.sqrt(2.0 * RHO * math.pi * tr.radius ** 2)


def test_yaw_rate_is_damped_and_pitch_is_mirror_symmetric(model, hover):
    """A yaw rate moves the tail sideways, which changes its axial flow: the tail's yaw moment opposes it
    (damping, both signs); and a negative pitch in still air is the positive pitch's mirror image."""
    ref = _outputs(model, hover)["yaw_moment_tail_Nm"]
    right = _outputs(model, hover, rates=(0.0, 0.0, 0.5))["yaw_moment_tail_Nm"]
    left = _outputs(model, hover, rates=(0.0, 0.0, -0.5))["yaw_moment_tail_Nm"]
    assert right < ref < left
    up, down = _outputs(model, hover, tail=0.15), _outputs(model, hover, tail=-0.15)
    assert down["thrust_tail_N"] == pytest.approx(-up["thrust_tail_N"], rel=1e-12)
    assert down["torque_tail_Nm"] == pytest.approx(up["torque_tail_Nm"], rel=1e-12)
    assert down["induced_velocity_tail_m_s"] == pytest.approx(-up["induced_velocity_tail_m_s"], rel=1e-12)


def test_tail_model_error_is_measured(model):
    """The tail's model-error rows (windhover.experiments.paper_e.tail_model_error_rows): the plant's yaw
    moment balances its main-rotor torque in still air, and the closed forms differ from the plant's tail
    (thrust at the plant's pitch) by a non-zero amount in every trimmed wind."""
    from windhover.experiments import paper_e

    rows = paper_e.tail_model_error_rows((0.0, 6.0))
    ok = [r for r in rows if "trim_error" not in r]
    assert {r["direction"] for r in ok} == {"head", "right", "left"}
    for r in ok:
        assert abs(r["thrust_tail_model_N"] / r["thrust_tail_plant_N"] - 1.0) > 0.005
        assert r["yaw_moment_model_Nm"] < 0.0 and r["yaw_moment_plant_Nm"] < 0.0
