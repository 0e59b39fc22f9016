"""The Aalborg University Corona of Paper E (thesis ch. 9): a 1 kg fixed-pitch electric helicopter.

Thesis sec. 9.6: "a 1 kg fixed pitch electric helicopter ... powered from a
power supply on the ground through wires ... control signals to the servos
are transmitted through a standard RC system". The airframe is the Lite
Machines Corona (single main rotor of 0.762 m, fixed blade pitch, flybar,
a tail rotor geared to the main drive train with a pitch servo and a tail
gyro; three servos: lateral, longitudinal, tail). Thrust is set through the
rotor speed (the fixed-pitch variant of the feedforward, eq. 9.38), so the
throttle drives an ESC and a brushless motor. See docs/airframes/corona.md
for the choices, the parameter scaling and the state vector.

Controls ``u = (throttle, lateral, longitudinal, tail)``:

* ``throttle`` [1], 0..1: ESC duty command (first-order ESC lag).
* ``lateral`` [rad]: steady-state main-blade lateral cyclic, positive tilts
  the tip-path plane (TPP) to the right: roll right, move east at yaw 0.
* ``longitudinal`` [rad]: steady-state longitudinal cyclic, positive tilts
  the TPP forward: nose down, move north at yaw 0.
* ``tail`` [rad]: tail blade pitch, positive pushes the tail to the right
  (+y body), i.e. yaws the nose left against the main-rotor torque.

Model, per concern (equation numbers of the thesis):

* main rotor: NOT the closed forms the autopilot's feedforward inverts (the plant must not be the
  controller's model): blade-element forces summed numerically over span and azimuth
  (:mod:`sitl.dynamics.blade_element`: exact inflow angle, stall, drag polar, root cut-out), annulus
  momentum inflow with Prandtl tip loss and Drees' skewed wake as six dynamic-inflow states, and the TPP
  from the multiblade flap equations driven by the quadrature's flap moments (precession, hub spring,
  rigging phase); docs/airframes/corona.md "Plant versus feedforward model";
* flybar (stabiliser bar): its own first-order TPP (Lock number gamma_s),
  mixed into the main blades through the Bell-Hiller gain; in steady state it
  equals the swash-plate cyclic, as (9.17) assumes;
* servos: second order; motor: back-EMF/torque constant, resistance of
  winding, ESC and the ground wires, viscous loss; rotor speed as a state;
* tail rotor at n_t Omega: NOT the closed forms either: the same quadrature in the tail's shaft frame
  (side wind, yaw and roll rate as axial flow, head wind and heave as edgewise flow), a rigid hub whose
  first-harmonic root moments reach the body, and the annulus momentum inflow with tip loss at its
  equilibrium (:func:`sitl.dynamics.blade_element.make_quasi_steady_inflow`: the tail's dynamic inflow,
  about 600 1/s, is faster than the 200 Hz step);
* fuselage drag in the rotor downwash; skid contact from ``rigid_body``.

Sign conventions of the thesis versus ours: our ``longitudinal`` equals the
thesis theta_lon (positive forward), our ``lateral`` is -theta_lat (the
thesis' a_lat = -2K mu_y - theta_lat tilts away from +theta_lat), our TPP
states are flap_lon = -a_lon (forward positive) and flap_lat = -a_lat.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.config import param
from sitl.dynamics.base import RIGID_STATE_NAMES, RIGID_STATE_UNITS, Env, G
from sitl.dynamics.blade_element import (
    N_RADIAL,
    RotorGeometry,
    annulus_inflow_rates,
    flap_damping,
    flap_rates,
    make_grid,
    make_quasi_steady_inflow,
    make_rotor,
)
from sitl.dynamics.rigid_body import GroundParams, rigid_body_rhs, skid_points
from windlink.frames import Vec3, quat_from_euler

# Below this rotor speed the rotor aerodynamics that need forward speed (blow-back,
# mu^2 terms, rate coupling of the flapping) fade out smoothly: the first-order
# flapping model and blade-element theory are meaningless for a stopped rotor.
FADE_FRACTION = 0.25          # of the hover rotor speed estimate
REST_TIME_CONSTANT = 0.1      # s, TPP/flybar relaxation to the shaft when the rotor is stopped
# Regularisation of 1/(Omega R) in the advance and inflow ratios (m/s).
TIP_EPS = 0.01

EXTRA_STATE_NAMES = (
    "esc_duty", "omega_rotor",
    "servo_lat", "servo_lat_rate", "servo_lon", "servo_lon_rate", "servo_tail", "servo_tail_rate",
    "flybar_lat", "flybar_lon", "flap_lat", "flap_lon",
    *(f"inflow_{i + 1}" for i in range(N_RADIAL)),
)
EXTRA_STATE_UNITS = (
    "1", "rad/s", "rad", "rad/s", "rad", "rad/s", "rad", "rad/s", "rad", "rad", "rad", "rad",
    *("m/s" for _ in range(N_RADIAL)),
)
I_INFLOW = 25   # first annulus induced velocity (root to tip, the quadrature's radial nodes)
CONTROL_NAMES = ("throttle", "lateral", "longitudinal", "tail")
CONTROL_UNITS = ("1", "rad", "rad", "rad")


@dataclass(frozen=True)
class BodyParams:
    """Mass and principal inertia about the centre of mass (J diagonal, eq. 10.8)."""

    mass: float = param("kg", 0.1, 20.0)
    jxx: float = param("kg m^2", 1e-5, 10.0)
    jyy: float = param("kg m^2", 1e-5, 10.0)
    jzz: float = param("kg m^2", 1e-5, 10.0)


@dataclass(frozen=True)
class MainRotorParams:
    """Fixed-pitch main rotor: blade element data (9.4)-(9.10), hub geometry and stiffness."""

    radius: float = param("m", 0.05, 3.0)
    chord: float = param("m", 0.005, 0.5)
    blades: float = param("1", 2.0, 8.0)
    lift_slope: float = param("1/rad", 2.0, 7.0)
    cd0: float = param("1", 0.001, 0.1)
    pitch: float = param("rad", 0.0, 0.35)          # fixed collective theta_col of (9.2)
    twist: float = param("rad", -0.35, 0.35)        # theta_t of (9.2), linear twist
    blade_inertia: float = param("kg m^2", 1e-6, 1.0)   # one blade about the flapping hinge, I_b (9.13)
    hub_x: float = param("m", -0.5, 0.5)            # hub x (FRD), + ahead of the CoM
    hub_height: float = param("m", 0.0, 1.0)        # hub height above the CoM
    hub_stiffness: float = param("N m/rad", 0.0, 1e3)   # hub moment per rad of TPP tilt
    cyclic_limit: float = param("rad", 0.01, 0.5)   # |lateral|, |longitudinal|
    # Beyond the closed forms (sitl/dynamics/blade_element.py): the plant's own blade element.
    root_cutout: float = param("1", 0.0, 0.5)       # r0 / R, inboard end of the lifting blade
    cd2: float = param("1", 0.0, 5.0)               # drag polar C_d = C_d0 + C_d2 alpha^2 (alpha in rad)
    stall_angle: float = param("rad", 0.05, 0.5)    # lift constant beyond |alpha| = stall angle
    control_phase: float = param("rad", -0.5, 0.5)  # swash-plate phase: pitch harmonics at psi + delta


@dataclass(frozen=True)
class FlybarParams:
    """Stabiliser bar: its own flapping rotor mixed into the blades (Bell-Hiller)."""

    lock_number: float = param("1", 0.05, 10.0)
    hiller_gain: float = param("1", 0.0, 1.0)       # share of the blade cyclic from the flybar
    inertia: float = param("kg m^2", 0.0, 1.0)      # about the shaft (adds to the rotor inertia)


@dataclass(frozen=True)
class TailRotorParams:
    """Tail rotor geared to the main rotor, pitch controlled, rigid hub (blade-element quadrature)."""

    radius: float = param("m", 0.01, 1.0)
    chord: float = param("m", 0.002, 0.2)
    blades: float = param("1", 2.0, 8.0)
    lift_slope: float = param("1/rad", 2.0, 7.0)
    cd0: float = param("1", 0.001, 0.1)
    gear_ratio: float = param("1", 1.0, 20.0)       # tail rotor speed / main rotor speed
    arm: float = param("m", 0.05, 3.0)              # hub distance behind the CoM
    height: float = param("m", -0.5, 0.5)           # hub height above the CoM
    pitch_min: float = param("rad", -0.6, 0.0)
    pitch_max: float = param("rad", 0.0, 0.6)
    inertia: float = param("kg m^2", 0.0, 0.1)      # about its own shaft
    # The tail's own blade element (sitl/dynamics/blade_element.py), beyond the closed forms of the autopilot.
    root_cutout: float = param("1", 0.0, 0.5)       # r0 / R
    cd2: float = param("1", 0.0, 5.0)               # drag polar C_d = C_d0 + C_d2 alpha^2 (alpha in rad)
    stall_angle: float = param("rad", 0.05, 0.5)    # lift constant beyond |alpha| = stall angle


@dataclass(frozen=True)
class DriveParams:
    """Ground supply, wires, ESC, brushless motor and gear to the main rotor."""

    supply_voltage: float = param("V", 1.0, 60.0)
    wire_resistance: float = param("ohm", 0.0, 2.0)     # both ground wires, out and back
    motor_resistance: float = param("ohm", 0.001, 2.0)  # winding plus ESC switches
    back_emf: float = param("V s/rad", 1e-4, 0.1)       # K_e = K_t (SI), 1/Kv
    friction: float = param("N m s/rad", 0.0, 1e-3)     # viscous loss on the motor shaft
    motor_inertia: float = param("kg m^2", 0.0, 1e-3)   # armature
    gear_ratio: float = param("1", 1.0, 50.0)           # motor speed / main rotor speed
    efficiency: float = param("1", 0.5, 1.0)            # gear train
    esc_time_constant: float = param("s", 0.001, 0.5)


@dataclass(frozen=True)
class ServoParams:
    """Second-order servos (lateral, longitudinal, tail)."""

    natural_frequency: float = param("rad/s", 5.0, 300.0)
    damping: float = param("1", 0.1, 2.0)


@dataclass(frozen=True)
class FuselageParams:
    """Equivalent flat-plate areas (drag coefficient included) along the body axes."""

    area_x: float = param("m^2", 0.0, 2.0)
    area_y: float = param("m^2", 0.0, 2.0)
    area_z: float = param("m^2", 0.0, 2.0)


@dataclass(frozen=True)
class Params:
    body: BodyParams
    main_rotor: MainRotorParams
    flybar: FlybarParams
    tail_rotor: TailRotorParams
    drive: DriveParams
    servo: ServoParams
    fuselage: FuselageParams
    ground: GroundParams


def solve_inflow(
    t0: float, kb: float, two_rho_a: float, vh2: float, wz: float, _sqrt: Any = math.sqrt
) -> float:
    """Induced velocity v_i (m/s, down the shaft) of the momentum-inflow rotor, eq. (9.24)-(9.25).

    Blade element (9.23) written dimensionally is linear in v_i: T = t0 - kb v_i
    (kb = K Omega R / 2 >= 0). Momentum theory: T = 2 rho A v_i sqrt(vh2 + (wz - v_i)^2)
    with vh2 the squared in-plane air speed and wz the air speed along the
    shaft (down positive). The quartic of (9.25) is solved by Newton's method,
    safeguarded by bisection on a bracket of the root. Negative thrust
    (t0 < 0) is the mirror image v -> -v, wz -> -wz.
    """
    if t0 <= 0.0:
        if t0 == 0.0:
            return 0.0
        return -solve_inflow(-t0, kb, two_rho_a, vh2, -wz)
    # Two upper bounds of the root when wz <= 0 (sqrt(...) >= |v - wz| and >= sqrt(vh2));
    # F is convex there, so Newton from above converges monotonically.
    bq = kb - two_rho_a * wz
    v = 2.0 * t0 / (bq + _sqrt(bq * bq + 4.0 * two_rho_a * t0))
    if vh2 > 0.0:
        vf = t0 / (two_rho_a * _sqrt(vh2) + kb)
        if vf < v:
            v = vf
    # Bracket: F(0) = -t0 < 0; at hi both v >= sqrt(t0/2rhoA) and v - wz >= sqrt(t0/2rhoA).
    lo = 0.0
    hi = (wz if wz > 0.0 else 0.0) + _sqrt(t0 / two_rho_a)
    if not (lo < v <= hi):
        v = 0.5 * (lo + hi)
    for _ in range(60):
        d = wz - v
        s = _sqrt(vh2 + d * d)
        f = two_rho_a * v * s + kb * v - t0
        if f > 0.0:
            hi = v
        else:
            lo = v
        df = two_rho_a * (s - v * d / s) + kb if s > 0.0 else two_rho_a + kb
        vn = v - f / df if df > 0.0 else 0.5 * (lo + hi)
        if not (lo <= vn <= hi):
            vn = 0.5 * (lo + hi)
        elif abs(vn - v) <= 1e-8 * (1.0 + v):
            # Quadratic convergence: the error after this step is O(1e-16).
            return vn
        v = vn
    return v


def _fade(omega: float, omega_fade: float) -> float:
    """Smoothstep 0 -> 1 over 0 <= omega <= omega_fade (C1)."""
    if omega >= omega_fade:
        return 1.0
    if omega <= 0.0:
        return 0.0
    s = omega / omega_fade
    return s * s * (3.0 - 2.0 * s)


@dataclass(frozen=True)
class HoverEstimate:
    """Closed-form still-air hover (no download, no tilt): a guess and a cross-check."""

    omega: float          # main rotor speed, rad/s
    induced: float        # v_i, m/s
    torque_main: float    # N m
    thrust_tail: float    # N
    tail_pitch: float     # rad
    current: float        # A
    throttle: float       # 1
    lateral: float        # rad


def hover_estimate(p: Params, rho: float = 1.225) -> HoverEstimate:
    """Hover from (9.23)-(9.25) with T = M g and mu = 0, in closed form.

    v_h = sqrt(T/(2 rho A)); (9.23) dimensional, T = K OR (OR c + ... - v_h/2), is a
    quadratic in the tip speed OR; tail from Q = l_t T_t; motor from the torque
    balance; lateral cyclic from the roll-moment balance of the tail thrust.
    """
    mr, tr, dr = p.main_rotor, p.tail_rotor, p.drive
    w = p.body.mass * G
    area = math.pi * mr.radius ** 2
    k = 0.5 * rho * mr.lift_slope * mr.blades * mr.chord * mr.radius
    vh = math.sqrt(w / (2.0 * rho * area))
    c = mr.pitch / 3.0 + mr.twist / 4.0
    b = k * vh / 2.0
    tip = (b + math.sqrt(b * b + 4.0 * k * c * w)) / (2.0 * k * c)
    om = tip / mr.radius
    q = rho * mr.blades * mr.chord * mr.radius ** 2 * mr.cd0 / 8.0 * tip * tip + w * vh / om
    tt = q / tr.arm
    at = math.pi * tr.radius ** 2
    kt = 0.5 * rho * tr.lift_slope * tr.blades * tr.chord * tr.radius
    tip_t = tr.gear_ratio * om * tr.radius
    vt = math.sqrt(tt / (2.0 * rho * at))
    th_t = 3.0 * (tt / (kt * tip_t) + vt / 2.0) / tip_t
    qt = (rho * tr.blades * tr.chord * tr.radius ** 2 * tr.cd0 / 8.0 * tip_t ** 2
          + tt * vt / (tr.gear_ratio * om))
    load = q + tr.gear_ratio * qt
    n = dr.gear_ratio
    cur = (load / n + dr.friction * n * om) / (dr.efficiency * dr.back_emf)
    duty = (dr.back_emf * n * om + cur * (dr.motor_resistance + dr.wire_resistance)) / dr.supply_voltage
    lat = -tr.height * tt / (mr.hub_stiffness + mr.hub_height * w)
    return HoverEstimate(om, vh, q, tt, th_t, cur, duty, lat)


def _make_core(p: Params, skids: tuple[tuple[float, float, float], ...], omega_fade: float) -> tuple[Any, Any]:
    """The vector field as a closure over plain floats (``diag`` returns the diagnostics instead) and the
    main rotor's quadrature grid."""
    bd, mr, fb, tr, dr, sv, fu = p.body, p.main_rotor, p.flybar, p.tail_rotor, p.drive, p.servo, p.fuselage
    mass, jxx, jyy, jzz = bd.mass, bd.jxx, bd.jyy, bd.jzz
    ground = p.ground
    clear_pd = -max((math.sqrt(sx * sx + sy * sy + sz * sz) for sx, sy, sz in skids), default=0.0)

    # Main rotor: the blade-element quadrature of sitl/dynamics/blade_element.py (not the closed forms
    # 9.15-9.25 the feedforward inverts); its grid's tip loss at the closed-form hover inflow.
    R = mr.radius
    th0 = mr.pitch
    geom = RotorGeometry(R, mr.chord, mr.blades, mr.lift_slope, mr.cd0, mr.cd2, mr.stall_angle,
                         mr.root_cutout, mr.twist, mr.control_phase)
    est = hover_estimate(p)
    grid = make_grid(geom, est.induced / (est.omega * R))
    loads = make_rotor(geom, grid)
    damp1 = flap_damping(geom, grid)          # D / (rho Omega)
    gyro1 = 2.0 * mr.blade_inertia            # 2 I_b (times Omega)
    k_blade = 2.0 * mr.hub_stiffness / mr.blades   # hub moment K_hub b = (blades/2) K_blade b
    hx, hh, kbeta = mr.hub_x, mr.hub_height, mr.hub_stiffness
    cyc = mr.cyclic_limit
    n_in = N_RADIAL
    asarray = np.asarray
    # Flybar: 1/tau_s = gamma_s Omega / 16 at the sea-level density of its Lock number.
    lock_s = fb.lock_number / 16.0 / 1.225
    kh = fb.hiller_gain
    kbell = 1.0 - kh
    j_main = mr.blades * mr.blade_inertia + fb.inertia

    # Tail rotor: its own quadrature in the tail's shaft frame (x_t = x, y_t = z, z_t = -y of the body: thrust
    # -z_t = +y; the blade turns "anticlockwise seen from above" in that frame, which is top blade aft), no
    # flapping (rigid hub: the first-harmonic flap moments reach the body), quasi-steady annulus inflow.
    geom_t = RotorGeometry(tr.radius, tr.chord, tr.blades, tr.lift_slope, tr.cd0, tr.cd2, tr.stall_angle,
                           tr.root_cutout, 0.0, 0.0)
    tip_t0 = tr.gear_ratio * est.omega * tr.radius
    grid_t = make_grid(geom_t, math.sqrt(est.thrust_tail / (2.0 * 1.225 * math.pi * tr.radius ** 2)) / tip_t0)
    loads_t = make_rotor(geom_t, grid_t, rigid=True)
    inflow_t = make_quasi_steady_inflow(geom_t, grid_t, iterations=2)
    half_bt = 0.5 * tr.blades
    nt, lt, ht = tr.gear_ratio, tr.arm, tr.height
    tmin, tmax = tr.pitch_min, tr.pitch_max

    # Drive.
    vs, rtot, ke = dr.supply_voltage, dr.wire_resistance + dr.motor_resistance, dr.back_emf
    ng, eta, bfric = dr.gear_ratio, dr.efficiency, dr.friction
    j_eff = j_main + dr.motor_inertia * ng * ng + tr.inertia * nt * nt
    inv_j = 1.0 / j_eff
    inv_esc = 1.0 / dr.esc_time_constant
    wn2 = sv.natural_frequency ** 2
    zw2 = 2.0 * sv.damping * sv.natural_frequency
    sx_, sy_, sz_ = 0.5 * fu.area_x, 0.5 * fu.area_y, 0.5 * fu.area_z
    inv_rest = 1.0 / REST_TIME_CONSTANT
    tip_eps2 = TIP_EPS * TIP_EPS
    sqrt = math.sqrt

    def core(t: float, x: Sequence[float], u: Sequence[float], env: Env, diag: bool = False) -> Any:
        rho = env.rho
        wind = env.wind_ned
        q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
        p_, q_, r_ = x[10], x[11], x[12]
        # Air-relative velocity in body axes, R^T (v - wind).
        an, ae, ad = x[3] - wind[0], x[4] - wind[1], x[5] - wind[2]
        bx = (1 - 2 * (q2 * q2 + q3 * q3)) * an + 2 * (q1 * q2 + q0 * q3) * ae + 2 * (q1 * q3 - q0 * q2) * ad
        by = 2 * (q1 * q2 - q0 * q3) * an + (1 - 2 * (q1 * q1 + q3 * q3)) * ae + 2 * (q2 * q3 + q0 * q1) * ad
        bz = 2 * (q1 * q3 + q0 * q2) * an + 2 * (q2 * q3 - q0 * q1) * ae + (1 - 2 * (q1 * q1 + q2 * q2)) * ad

        duty, om = x[13], x[14]
        s_lat, s_latd, s_lon, s_lond, s_tl, s_tld = x[15], x[16], x[17], x[18], x[19], x[20]
        c_lat, c_lon, b_lat, b_lon = x[21], x[22], x[23], x[24]
        # Commands clamped to the servo travel / ESC range.
        thr = u[0]
        thr = 0.0 if thr < 0.0 else (1.0 if thr > 1.0 else thr)
        u_lat = u[1]
        u_lat = -cyc if u_lat < -cyc else (cyc if u_lat > cyc else u_lat)
        u_lon = u[2]
        u_lon = -cyc if u_lon < -cyc else (cyc if u_lon > cyc else u_lon)
        u_tl = u[3]
        u_tl = tmin if u_tl < tmin else (tmax if u_tl > tmax else u_tl)

        om_p = om if om > 0.0 else 0.0
        f = 1.0 if om_p >= omega_fade else _fade(om_p, omega_fade)

        # Blade cyclic: Bell (swash plate) plus Hiller (flybar tilt relative to the shaft).
        th_lat = kbell * s_lat + kh * c_lat
        th_lon = kbell * s_lon + kh * c_lon

        # ---- main rotor: hub air velocity w + omega x r_hub, r_hub = (hx, 0, -hh).
        ux = bx - q_ * hh
        uy = by + r_ * hx + p_ * hh
        uz = bz - q_ * hx
        # ---- tail rotor at r = (-lt, 0, -ht), thrust along +y, induced flow along -y. Hub air velocity and
        # body rates in the tail's frame (x_t, y_t, z_t) = (x, z, -y): side wind, yaw rate (l_T r) and the
        # roll rate reach it as axial flow, a head wind and the heave as edgewise flow.
        omt = nt * om_p
        tux = bx - q_ * ht
        tuy = by - r_ * lt + p_ * ht
        tuz = bz + q_ * lt
        v_ann = asarray(x[I_INFLOW:I_INFLOW + n_in], dtype=float)
        v_t = inflow_t(rho, omt, s_tl, tux, tuz, -tuy, p_, r_, -q_)
        fxm, fym, fzm, qm, m_cos, m_sin, d_thrust, vi, kx = loads(
            rho, om_p, th0, th_lat, th_lon, b_lat, b_lon, ux, uy, uz, p_, q_, r_, v_ann)
        fxt, fyt, fzt, qt, mct, mst, _, vit, _ = loads_t(
            rho, omt, s_tl, 0.0, 0.0, 0.0, 0.0, tux, tuz, -tuy, p_, r_, -q_, v_t)
        if f < 1.0:
            # Spinning up or stopped: blade-element theory of a rotating blade fades out (a parked rotor
            # is held by the motor's cogging; its blades' drag is in the fuselage areas).
            fxm, fym, fzm, qm, m_cos, m_sin, d_thrust = (f * fxm, f * fym, f * fzm, f * qm, f * m_cos,
                                                         f * m_sin, f * d_thrust)
            fxt, fyt, fzt, qt, mct, mst = f * fxt, f * fyt, f * fzt, f * qt, f * mct, f * mst
        thrust = -fzm
        thrust_t = -fzt
        # Rigid tail hub: the blades' root moments, -(b/2) (M_s, M_c) about (x_t, y_t) = body (x, z).
        mxt, mzt = -half_bt * mst, -half_bt * mct
        vh2 = ux * ux + uy * uy
        dv_ann = annulus_inflow_rates(rho, grid, d_thrust, v_ann, vh2, uz, R)
        wzv = uz - vi                          # (9.1): lambda Omega R with the mean induced velocity
        itip = om_p * R / ((om_p * R) ** 2 + tip_eps2)
        # TPP: the multiblade flap equations driven by the quadrature's flap moments; below the fade
        # speed the gyroscopic and damping terms use the fade speed and the disc relaxes to the shaft.
        om_e = om_p if om_p > omega_fade else omega_fade
        dfl_lat, dfl_lon = flap_rates(m_cos, m_sin, b_lat, b_lon, p_, q_, rho * damp1 * om_e, gyro1 * om_e,
                                      k_blade)
        db_lat = f * dfl_lat - (1.0 - f) * inv_rest * b_lat
        db_lon = f * dfl_lon - (1.0 - f) * inv_rest * b_lon
        inv_tau_s = rho * lock_s * om_p + (1.0 - f) * inv_rest
        dc_lat = -f * p_ + inv_tau_s * (s_lat - c_lat)
        dc_lon = f * q_ + inv_tau_s * (s_lon - c_lon)

        # ---- drive: ESC duty -> motor current (no regenerative braking) -> shaft torque.
        wm = ng * om
        cur = (duty * vs - ke * wm) / rtot
        if cur < 0.0:
            cur = 0.0
        tau_shaft = ng * (eta * ke * cur - bfric * wm)
        omd = (tau_shaft - qm - nt * qt) * inv_j

        # ---- fuselage drag in the downwash (air at the fuselage: (w_x, w_y, w_z - v_i)).
        fz_air = bz - vi * f
        speed = sqrt(bx * bx + by * by + fz_air * fz_air)
        cq = -rho * speed
        fx = fxm + fxt + cq * sx_ * bx
        fy = fym + thrust_t + cq * sy_ * by
        fz = fzm + fyt + cq * sz_ * fz_air

        # ---- moments about the CoM: r x F of both hubs, hub stiffness, rotor reaction.
        tx = hh * fym + kbeta * b_lat + ht * thrust_t + mxt
        ty = -hh * fxm - hx * fzm - kbeta * b_lon - ht * fxt + lt * fyt
        # Yaw: the shaft torque that drives the main rotor (Q + J_main Omega_dot) reacts on
        # the body (rotor turns anticlockwise seen from above: reaction nose right).
        yaw_tail = mzt - lt * thrust_t
        tz = hx * fym + qm + j_main * omd + yaw_tail

        if diag:
            return {
                "thrust_main_N": thrust,
                "force_main_x_N": fxm,
                "force_main_y_N": fym,
                "drees_kx": kx,
                "thrust_tail_N": thrust_t,
                "force_tail_x_N": fxt,
                "force_tail_z_N": fyt,
                "moment_tail_hub_x_Nm": mxt,
                "moment_tail_hub_z_Nm": mzt,
                "yaw_moment_tail_Nm": yaw_tail,
                "torque_main_Nm": qm,
                "torque_tail_Nm": qt,
                "induced_velocity_m_s": vi,
                "induced_velocity_tail_m_s": vit,
                "weight_N": mass * G,
                "rotor_speed_rad_s": om,
                "rotor_speed_rpm": om * 30.0 / math.pi,
                "tail_rotor_speed_rad_s": nt * om,
                "motor_current_A": cur,
                "supply_power_W": cur * vs * duty,
                "shaft_power_W": tau_shaft * om,
                "esc_duty": duty,
                "inflow_ratio": wzv * itip,
                "advance_ratio": sqrt(ux * ux + uy * uy) * itip,
                "advance_ratio_x": ux * itip,
                "advance_ratio_y": uy * itip,
                "flap_moment_cos_Nm": m_cos,
                "flap_moment_sin_Nm": m_sin,
                "flap_lat_rad": b_lat,
                "flap_lon_rad": b_lon,
                "blade_cyclic_lat_rad": th_lat,
                "blade_cyclic_lon_rad": th_lon,
                "tail_pitch_rad": s_tl,
                "fuselage_drag_x_N": cq * sx_ * bx,
                "fuselage_drag_y_N": cq * sy_ * by,
                "fuselage_drag_z_N": cq * sz_ * fz_air,
                "yaw_reaction_Nm": qm + j_main * omd,
            }

        out = rigid_body_rhs(
            x, (fx, fy, fz), (tx, ty, tz), mass, jxx, jyy, jzz, env.force_ned,
            ground if x[2] > clear_pd else None, skids,
        )
        out += (
            (thr - duty) * inv_esc,
            omd,
            s_latd, wn2 * (u_lat - s_lat) - zw2 * s_latd,
            s_lond, wn2 * (u_lon - s_lon) - zw2 * s_lond,
            s_tld, wn2 * (u_tl - s_tl) - zw2 * s_tld,
            dc_lat, dc_lon, db_lat, db_lon,
            *dv_ann.tolist(),
        )
        return out

    return core, grid


class CoronaModel:
    """Model protocol (docs/CONTRACTS.md) for the Corona of Paper E."""

    def __init__(self, params: Params, name: str, rate_hz: float) -> None:
        self.params = params
        self.name = name
        self.rate_hz = rate_hz
        self.mass = params.body.mass
        self.state_names = RIGID_STATE_NAMES + EXTRA_STATE_NAMES
        self.state_units = RIGID_STATE_UNITS + EXTRA_STATE_UNITS
        self.control_names = CONTROL_NAMES
        self.control_units = CONTROL_UNITS
        cyc = params.main_rotor.cyclic_limit
        self.control_limits = (
            (0.0, 1.0), (-cyc, cyc), (-cyc, cyc),
            (params.tail_rotor.pitch_min, params.tail_rotor.pitch_max),
        )
        self.skids = skid_points(params.ground)
        self.weight_n = self.mass * G
        self.hover = hover_estimate(params)
        self.omega_fade = FADE_FRACTION * self.hover.omega
        self._core, self._grid = _make_core(params, self.skids, self.omega_fade)
        # rhs(t, x, u, env) is the closure itself (diag defaults to False): no extra call layer.
        self.rhs = self._core

    def initial_state(
        self, pos_ned: Vec3 = (0.0, 0.0, 0.0), yaw: float = 0.0, landed: bool = True
    ) -> list[float]:
        """Level at rest. Landed: on the skids at static deflection, motor off, rotor stopped.

        Airborne: at ``pos_ned`` with the rotor at the closed-form hover speed and the
        ESC at the hover duty, so a start in the air does not begin with a free fall.
        """
        q = quat_from_euler(0.0, 0.0, yaw)
        pd = float(pos_ned[2])
        h = self.hover
        if landed:
            n = len(self.skids)
            pd = -sum(s[2] for s in self.skids) / n + self.weight_n / (n * self.params.ground.stiffness)
            duty, om, tail, lat, vi = 0.0, 0.0, 0.0, 0.0, 0.0
        else:
            duty, om, tail, lat, vi = h.throttle, h.omega, h.tail_pitch, h.lateral, h.induced
        return [
            float(pos_ned[0]), float(pos_ned[1]), pd, 0.0, 0.0, 0.0, *q, 0.0, 0.0, 0.0,
            duty, om, lat, 0.0, 0.0, 0.0, tail, 0.0, lat, 0.0, lat, 0.0, *([vi] * N_RADIAL),
        ]

    def hover_controls_guess(self) -> list[float]:
        """The closed-form hover of :func:`hover_estimate`."""
        h = self.hover
        return [h.throttle, h.lateral, 0.0, h.tail_pitch]

    def outputs(self, t: float, x: Sequence[float], u: Sequence[float], env: Env) -> dict[str, float]:
        return self._core(t, x, u, env, True)


def build(params: Params, header: Any) -> CoronaModel:
    """Model of an airframe file whose ``[airframe] model = "corona"``."""
    return CoronaModel(params, header.name, header.rate_hz)


__all__ = ["CoronaModel", "HoverEstimate", "Params", "build", "hover_estimate", "solve_inflow"]
