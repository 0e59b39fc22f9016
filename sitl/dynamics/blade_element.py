"""Blade-element rotor by numerical quadrature over span and azimuth (the simulated Corona's main rotor).

The plant must not be the controller's own model (docs/airframes/corona.md "Plant versus feedforward
model"): the autopilot's feedforward inverts the closed forms of thesis eq. (9.15)-(9.25) (uniform
momentum inflow, small angles, linear lift, constant profile drag, the leading terms of the in-plane
forces). This module computes the rotor loads the way those closed forms were derived, but without
their approximations, by summing the element forces on a fixed grid:

* radius: ``N_RADIAL`` Gauss-Legendre nodes on [r0 R, R] (root cut-out r0), azimuth: ``N_AZIMUTH``
  equally spaced blade positions (the trapezoid rule, exact for harmonics below ``N_AZIMUTH``);
  weights, sines and cosines are computed once, the sums are numpy reductions over a 6 x 12 array;
* element velocities from the full kinematics: hub air velocity, body rates (omega x r), rotor speed
  relative to the body yaw rate, flapping velocity of the tip-path plane (TPP), the coning-free TPP
  tilt of the element normal; exact inflow angle phi = atan2(U_P, U_T) and dynamic pressure
  1/2 rho (U_T^2 + U_P^2);
* aerofoil: lift slope a up to the stall angle, constant lift beyond it; drag polar
  C_d = C_d0 + C_d2 alpha^2;
* inflow: blade-element momentum per annulus (one induced velocity per radial node, a state of the
  plant: dynamic inflow with the apparent mass of Pitt-Peters' uniform mode shared out by area),
  Prandtl's tip-loss factor F(r) in the annulus momentum balance dT = 4 pi rho F r v |V| dr, and
  Drees' linear skewed-wake distribution v(r, psi) = v(r) (1 + k_x r/R cos psi_w + k_y r/R sin psi_w)
  (Leishman, Principles of Helicopter Aerodynamics, 2nd ed., eq. 3.164-3.166);
* flapping: the element normal forces give the blade's flap moment at every azimuth; its first
  harmonics drive the TPP through the multiblade flap equations (see :func:`flap_rates`).

Geometry (FRD body axes, shaft along z): the rotor turns anticlockwise seen from above (its reaction
yaws the nose right, the tail rotor pushes right), blade azimuth psi from the tail, psi = 90 deg on
the right (advancing side in forward flight): blade direction e_r = (-cos psi, sin psi, 0), blade
velocity direction e_t = (sin psi, cos psi, 0). Flapping beta(psi) = b_lon cos psi - b_lat sin psi
(b_lon > 0: disc tilted forward, b_lat > 0: to the right, the plant's TPP states). Blade pitch
theta = th0 + twist r/R - th_lat cos(psi + delta) - th_lon sin(psi + delta) with the steady blade cyclic
(th_lat, th_lon) of the controls and the swash-plate phase delta (rigging).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

N_RADIAL = 6
N_AZIMUTH = 12
# Pitt-Peters uniform-inflow apparent mass 8/3 rho R^3 (per unit thrust of the disc); per unit span of
# an annulus at r its share by area, 2 r dr / R^2: m'(r) = 16/3 rho R r.
APPARENT_MASS_SPAN = 16.0 / 3.0
DREES_KX_LIMIT = 2.0
MIN_SPEED = 1e-6   # m/s, floors of the wake-skew expressions (S + V_z, Vh)
# m^2/s^2 under the momentum mass-flow speed's square root: finite Newton steps at zero thrust and air speed.
SPEED_EPS2 = 1e-12


@dataclass(frozen=True)
class RotorGeometry:
    """What the quadrature needs of a rotor (SI)."""

    radius: float
    chord: float
    blades: float
    lift_slope: float
    cd0: float
    cd2: float
    stall_angle: float
    root_cutout: float      # r0 / R
    twist: float
    control_phase: float    # rad, swash-plate phase delta


@dataclass(frozen=True)
class Grid:
    """Quadrature nodes: radii (m), Gauss weights (m), azimuth sines/cosines, tip-loss factors."""

    r: np.ndarray           # (N_RADIAL,)
    w: np.ndarray           # (N_RADIAL,)
    cos: np.ndarray         # (N_AZIMUTH,)
    sin: np.ndarray         # (N_AZIMUTH,)
    tip_loss: np.ndarray    # (N_RADIAL,), Prandtl F at the hover inflow


def make_grid(g: RotorGeometry, hover_inflow_ratio: float,
              n_radial: int = N_RADIAL, n_azimuth: int = N_AZIMUTH) -> Grid:
    """Gauss-Legendre radii on [r0 R, R], equally spaced azimuths, Prandtl's tip loss.

    Prandtl: F = 2/pi acos(exp(-f)), f = b/2 (1 - x)/(x phi), phi = lambda/x the inflow angle of
    uniform hover inflow ``hover_inflow_ratio`` (Leishman eq. 3.121-3.122); it is evaluated once at
    that inflow (the factor changes little with thrust near hover and the grid stays fixed).
    """
    x, wx = np.polynomial.legendre.leggauss(n_radial)
    r0 = g.root_cutout
    xr = r0 + (1.0 - r0) * 0.5 * (x + 1.0)                 # fraction of R
    w = 0.5 * (1.0 - r0) * g.radius * wx
    psi = 2.0 * math.pi * np.arange(n_azimuth) / n_azimuth
    lam = max(hover_inflow_ratio, 1e-4)
    f = 0.5 * g.blades * (1.0 - xr) / (xr * (lam / xr))
    F = 2.0 / math.pi * np.arccos(np.exp(-f))
    return Grid(xr * g.radius, w, np.cos(psi), np.sin(psi), F)


def make_rotor(g: RotorGeometry, grid: Grid, small_angle: bool = False, drees: bool = True,
               rigid: bool = False) -> Any:
    """The rotor's load function ``loads(rho, om, th0, th_lat, th_lon, b_lat, b_lon, ux, uy, uz, p, q, r, v)``.

    ``om`` rotor speed relative to the body (rad/s), ``th0`` collective (fixed pitch), blade cyclic
    (rad), TPP tilt (rad), hub air velocity in body axes (m/s, vehicle minus wind plus omega x r_hub),
    body rates (rad/s), ``v`` the annulus induced velocities (m/s, down, one per radial node).
    Returns ``(fx, fy, fz, torque, m_cos, m_sin, dT, v_mean, kx)``: hub force on the body (N, body
    axes), aerodynamic drag torque about the shaft (N m, positive loads the motor), first-harmonic
    flap moments per blade (N m), thrust per unit span of each annulus, all blades, azimuth mean (N/m),
    area-weighted mean induced velocity (m/s) and Drees' k_x.

    ``small_angle``: U_P / U_T for the inflow angle, U_T^2 for the dynamic pressure, linear lift and
    constant drag everywhere (the assumptions of the closed forms 9.21-9.23); ``drees=False``: uniform
    inflow over the azimuth. Both for tests of the limits in which the closed forms must hold.
    ``rigid``: a rotor without flapping or cyclic pitch (the tail rotor): the cyclic and TPP arguments are
    ignored (taken as zero) and the terms that carry them are not computed; the flap moments are then the
    root moments the rigid hub passes to the body.
    """
    R = g.radius
    rr = grid.r[:, None]                     # (nr, 1)
    xr = rr / R
    w = grid.w
    c = grid.cos
    s = grid.sin
    # Swash-plate phase: the pitch harmonics seen at psi are those of psi + delta.
    cd_, sd_ = math.cos(g.control_phase), math.sin(g.control_phase)
    cp = c * cd_ - s * sd_                   # cos(psi + delta)
    sp = s * cd_ + c * sd_                   # sin(psi + delta)
    theta_tw = g.twist * xr
    na = c.size
    half_c = 0.5 * g.chord
    a_l, cd0, cd2, a_st = g.lift_slope, g.cd0, g.cd2, g.stall_angle
    nb = g.blades / na                        # blades times the azimuth mean
    wr = w * grid.r                           # moments about the hub / the hinge; area weights
    two_over_na = 2.0 / na
    area_sum = float(wr.sum())
    sqrt = math.sqrt
    arctan2, hypot, maximum, minimum = np.arctan2, np.hypot, np.maximum, np.minimum
    ones_na = np.ones(na)
    nb_ones = nb * ones_na                    # dT = fn @ nb_ones (a dot product is cheaper than sum)

    def loads(rho: float, om: float, th0: float, th_lat: float, th_lon: float, b_lat: float, b_lon: float,
              ux: float, uy: float, uz: float, p: float, q: float, r: float, v: np.ndarray
              ) -> tuple[float, float, float, float, float, float, np.ndarray, float, float]:
        # Written for few numpy calls (each costs about a microsecond whatever the size of the
        # 6 x 12 grid): scalar factors are combined in Python first, rows are (na,), columns (nr, 1).
        vh2 = ux * ux + uy * uy
        vh = sqrt(vh2)
        v_mean = float(v @ wr) / area_sum
        # Drees' skewed-wake gradients, written so that nothing divides by Vh (hover is regular):
        # k_x = 4/3 [(1 - cos chi) - 1.8 mu^2] / sin chi, k_y = -2 mu, tan chi = Vh / (v - uz).
        tip = om * R
        vz = v_mean - uz
        big_s = sqrt(vh2 + vz * vz)
        den = big_s + vz
        kx_vh = 4.0 / 3.0 * ((1.0 / den if den > MIN_SPEED else 0.0)
                             - (1.8 * big_s / (tip * tip) if tip > MIN_SPEED else 0.0))
        kx = kx_vh * vh
        if kx > DREES_KX_LIMIT or kx < -DREES_KX_LIMIT:
            kx = DREES_KX_LIMIT if kx > 0.0 else -DREES_KX_LIMIT
            kx_vh = kx / vh
        ky_vh = -2.0 / tip if tip > MIN_SPEED else 0.0
        if not drees:
            kx = kx_vh = ky_vh = 0.0
        # Rows over azimuth. Hub air velocity along e_t: v_t = ux sin + uy cos; along e_r:
        # v_r = uy sin - ux cos. Flapping beta = b_lon cos - b_lat sin; its 1/rev rate
        # -om (b_lon sin + b_lat cos); body rates give -(p sin + q cos) per unit radius in U_P.
        v_t = ux * s + uy * c
        if rigid:
            beta: Any = 0.0
            row_r = (-p) * s - q * c
            row_0: Any = -uz
        else:
            v_r = uy * s - ux * c
            beta = b_lon * c - b_lat * s
            row_r = (-(p + om * b_lon)) * s - (q + om * b_lat) * c        # U_P per unit radius
            row_0 = -uz - beta * v_r                                     # U_P, radius independent
        row_v = (kx_vh * ux + ky_vh * uy) * c + (ky_vh * ux - kx_vh * uy) * s   # Drees: k . (-v_r, v_t)/Vh
        vcol = v[:, None]
        ut = rr * (om - r) + v_t
        up = vcol + (vcol * xr) * row_v + rr * row_r + row_0
        theta = (th0 + theta_tw) if rigid else (th0 + theta_tw) - (th_lat * cp + th_lon * sp)
        if small_angle:
            vel = ut
            cl = a_l * (theta - up / ut)
            cd: Any = cd0
        else:
            vel = hypot(ut, up)
            alpha = theta - arctan2(up, ut)
            alpha = minimum(maximum(alpha, -a_st, out=alpha), a_st, out=alpha)
            cl = a_l * alpha
            cd = (cd2 * alpha) * alpha + cd0
        k = (rho * half_c) * vel
        fn = k * (cl * ut - cd * up)          # along the element normal (thrust), per unit span
        ftn = k * (cl * up + cd * ut)         # minus the component along e_t (drag against the rotation)
        fn_r = w @ fn                         # (na,): radial integrals
        ftn_r = w @ ftn
        fz = -nb * float(fn_r @ ones_na)
        if rigid:
            fx = -nb * float(ftn_r @ s)
            fy = -nb * float(ftn_r @ c)
        else:
            fx = nb * (float(fn_r @ (beta * c)) - float(ftn_r @ s))
            fy = -nb * (float(ftn_r @ c) + float(fn_r @ (beta * s)))
        torque = nb * float((wr @ ftn) @ ones_na)
        m_psi = wr @ fn                       # flap moment of a blade at each azimuth
        m_cos = two_over_na * float(m_psi @ c)
        m_sin = two_over_na * float(m_psi @ s)
        dT = fn @ nb_ones
        return fx, fy, fz, torque, m_cos, m_sin, dT, v_mean, kx

    return loads


def make_quasi_steady_inflow(g: RotorGeometry, grid: Grid, iterations: int = 3) -> Any:
    """The annulus induced velocities at their momentum equilibrium: ``inflow(rho, om, th0, ux, uy, uz, p, q, r)``.

    For a rotor whose dynamic inflow is faster than the simulation step (the Corona's tail rotor: apparent
    mass 16/3 rho R r against the annulus's momentum and blade-element slopes gives about 600 1/s at hover,
    |lambda| dt = 3 at 200 Hz, outside RK4's stability region 2.8), the inflow is the state the dynamic
    inflow of :func:`annulus_inflow_rates` relaxes to within a step: per annulus,

        A(r) - B(r) v = 4 pi rho F r v sqrt(Vh^2 + (uz - v)^2)

    the annulus momentum balance with Prandtl's tip loss F against the azimuth mean of the small-angle,
    linear-lift element thrust of :func:`make_rotor`'s kinematics (no flapping, no cyclic, uniform pitch
    ``th0``): A = b rho c a / 2 [th0 (r^2 (Omega - r_s)^2 + Vh^2/2) + uz r (Omega - r_s) + r (p ux + q uy)/2],
    B = b rho c a / 2 [r (Omega - r_s) - r Vh^2 / (Omega R^2)] (the last term Drees' lateral gradient k_y
    meeting the edgewise velocity; his k_x averages out). Solved by a FIXED number of Newton steps from the
    axial closed form of the quadratic (exact in hover, climb and axial descent; Newton on the convex
    residual converges from above in edgewise flow), so the result is a smooth, pure function for a
    right-hand side. The loads at this inflow come from the full quadrature (exact angles, drag polar,
    stall): its annulus thrust differs from A - B v by those effects only (the momentum residual,
    characterised in tests/physics/test_corona_tail_rotor.py). Returns the (N_RADIAL,) velocities (m/s,
    along the shaft's +z, i.e. against the thrust)."""
    # The balance divided by rho: a - b v = m v S with a = kc [...], b = kc [...], m = 4 pi F r. Python floats
    # over the few annuli: a fifth of the cost of the same arithmetic as numpy calls on 6-element arrays.
    rr = grid.r.tolist()
    mom = (4.0 * math.pi * grid.tip_loss * grid.r).tolist()
    kc = 0.5 * g.blades * g.chord * g.lift_slope
    r2 = g.radius * g.radius
    sqrt = math.sqrt
    asarray = np.asarray

    def inflow(rho: float, om: float, th0: float, ux: float, uy: float, uz: float, p: float, q: float,
               r: float) -> np.ndarray:
        vh2 = ux * ux + uy * uy
        om_rel = om - r
        c1 = kc * th0 * om_rel * om_rel
        c2 = kc * (uz * om_rel + 0.5 * (p * ux + q * uy))
        c3 = kc * 0.5 * th0 * vh2
        slope = om_rel - (vh2 / (om * r2) if om > MIN_SPEED else 0.0)
        kb = kc * slope if slope > 0.0 else 0.0
        e2 = vh2 + SPEED_EPS2
        out = []
        for ri, m in zip(rr, mom):
            a = (c1 * ri + c2) * ri + c3
            b = kb * ri
            # Negative thrust is the mirror image (a, uz, v) -> (-a, -uz, -v) of the balance.
            if a < 0.0:
                sg, a, w = -1.0, -a, -uz
            else:
                sg, w = 1.0, uz
            # Axial closed form of m v (v - w) + b v = a, without cancellation for either sign of bq.
            bq = b - m * w
            disc = sqrt(bq * bq + 4.0 * m * a)
            v = 2.0 * a / (bq + disc) if bq > 0.0 else (disc - bq) / (2.0 * m)
            # A root lies in [0, max(w, 0) + sqrt(a / m)] (the residual changes sign there); the Newton steps
            # are kept inside it, which matters in descent (w > 0), where the residual is not convex.
            hi = (w if w > 0.0 else 0.0) + sqrt(a / m)
            for _ in range(iterations):
                d = w - v
                sm = sqrt(d * d + e2)
                t = m * sm + b
                den = t - m * v * d / sm
                if den > 0.0:
                    v -= (v * t - a) / den
                    v = 0.0 if v < 0.0 else (hi if v > hi else v)
            out.append(sg * v)
        return asarray(out)

    return inflow


def flap_damping(g: RotorGeometry, grid: Grid) -> float:
    """D / (rho Omega): the blade's aerodynamic flap damping per unit flap rate, 1/2 a c sum w r^3 (m^4).

    The linear (unstalled, small inflow angle) derivative of the flap moment with respect to a slow
    change of the TPP's tilt rate; on the full span without cut-out it is I_b gamma / 8 / (rho Omega)."""
    return 0.5 * g.lift_slope * g.chord * float((grid.w * grid.r ** 3).sum())


def flap_rates(m_cos: float, m_sin: float, b_lat: float, b_lon: float, p: float, q: float,
               damping: float, gyro: float, spring: float) -> tuple[float, float]:
    """(d b_lat/dt, d b_lon/dt) of the multiblade flap equations, first order in the TPP's slow rates.

    A blade of flap inertia I_b on a hinge spring K at azimuth psi = Omega t obeys
    I_b (beta'' + Omega^2 beta) + K beta = M(psi) (the centrifugal stiffness I_b Omega^2). With
    beta = B_c cos psi + B_s sin psi (B_c = b_lon, B_s = -b_lat) slowly varying, beta'' + Omega^2 beta
    = 2 Omega (B_s' cos psi - B_c' sin psi) (the B'' terms, whose modes are near 1/rev, are dropped);
    the shaft's rates enter the Coriolis terms and the aerodynamics as flap rates of the disc
    relative to inertial space, B_c' - q and B_s' - p. Projected on cos and sin:

        2 I_b Omega (B_s' - p) + D B_c' = M_c - K B_c
        -2 I_b Omega (B_c' - q) + D B_s' = M_s - K B_s

    with M_c, M_s the first harmonics of the quadrature's flap moment (which already contains the body
    rates and the 1/rev flapping velocity) and D B' the damping of the slow rates. ``gyro`` = 2 I_b Omega,
    ``damping`` = D, ``spring`` = K (per blade). In hover this gives the regressing TPP mode
    -gamma Omega/16 and the steady rate response b_lon = 16 q/(gamma Omega) - p/Omega
    (tests/physics/test_corona_blade_element.py).
    """
    bc, bs = b_lon, -b_lat
    r1 = m_cos - spring * bc + gyro * p
    r2 = m_sin - spring * bs - gyro * q
    det = damping * damping + gyro * gyro
    dbc = (damping * r1 - gyro * r2) / det
    dbs = (gyro * r1 + damping * r2) / det
    return -dbs, dbc


def annulus_inflow_rates(rho: float, grid: Grid, dT: np.ndarray, v: np.ndarray, vh2: float, uz: float,
                         radius: float) -> np.ndarray:
    """dv/dt of each annulus: m'(r) dv/dt = dT/dr - 4 pi rho F r v sqrt(Vh^2 + (uz - v)^2) (m/s^2).

    Blade-element momentum theory per annulus with Prandtl's tip loss F; its equilibrium is the
    annulus momentum balance. Apparent mass per unit span m'(r) = 16/3 rho R r (Pitt-Peters' uniform
    mode 8/3 rho R^3 shared out by area)."""
    d = uz - v
    vm = np.sqrt(vh2 + d * d)
    momentum = 4.0 * math.pi * rho * grid.tip_loss * grid.r * v * vm
    return (dT - momentum) / (APPARENT_MASS_SPAN * rho * radius * grid.r)


__all__ = [
    "Grid", "N_AZIMUTH", "N_RADIAL", "RotorGeometry", "annulus_inflow_rates", "flap_damping", "flap_rates",
    "make_grid", "make_quasi_steady_inflow", "make_rotor",
]
