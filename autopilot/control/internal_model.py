"""Adaptive internal-model stabilizer of Papers D/F (thesis ch. 8 and 10, eq. 10.15-10.41).

Pure: explicit state (:class:`ImState`), named inputs (:class:`Measurement`) and outputs
(:class:`ImOutput`), no I/O, no ``sitl`` import. The controller knows only the nominal model
(:mod:`autopilot.control.simple_nominal`) and measurable quantities: position, velocity, the
attitude quaternion and body rates (and, in mode ``measured``, the disturbance force).

Frames are the thesis's: inertial x, y, z = NED (z'' = ... + g), body FRD, q body->NED.

Structure (summary of sec. 10.3, "Summary of the Control Design")
-----------------------------------------------------------------
Vertical (10.15, 10.18, 10.19)::

    T_M = (g M_0 + u) / (1 - sat_c(2 q1^2 + 2 q2^2))
    u = Psi_hat xi_z + k2 (z' + k1 z)
    xi_z' = (F + G Psi_hat) xi_z + k2 G (z' + k1 z) + F G M_0 z'
    Psi_hat_2' = gamma xi_z2 (z' + k1 z) - tas_d(Psi_hat_2),     Psi_hat = [1, Psi_hat_2]

Horizontal internal models (10.45, 10.46), one per axis i = x, y, sharing Psi_hat::

    xi_i' = (F + G Psi_hat) xi_i + k4 (i' + k3 i) G,     d_hat_i = Psi_hat xi_i

Desired attitude (10.31, 10.32), with D_i = K_d d_hat_i the estimated force::

    q_d = -K_d D~_1 [d_hat_y, d_hat_x],   D~_1 = s [[q0, -q3], [-q3, -q0]],
    s = (1 - sat_c(2 q1^2 + 2 q2^2)) / (2 (q0^2 + q3^2) (g M_0 + u))

with the tilt factors (1 - sat_c(.)) = cos(theta) and q0^2 + q3^2 = cos^2(theta/2) taken at the
desired attitude itself (``qd_exact``, the default; the printed form takes them at the measured q):
then ||q_d|| = sin(theta_d / 2), tan(theta_d) = K_d ||d_hat|| / (g M_0 + u), in closed form
(:func:`desired_attitude`).

(the printed "d_0" in D~_1 is d~_0.) Nested saturations (10.28, 10.29, Paper F's P_1, P_2;
zeta_1 = integrals of y, x and eta_q = integral of q3)::

    zeta_2 = (y, x) + lam1 sigma(K1/lam1 zeta_1)
    zeta_3 = (y', x', eta_q) + (lam2 sigma(K2/lam2 zeta_2), 0)
    q*     = -diag(1, -1, 1) lam3 sigma(K3/lam3 zeta_3)

Angular-velocity reference (10.35) and torque (10.23, 10.25)::

    omega_d = Q_d0 q_d',  q_r = q* + q_d  (horizontal part bounded by ``qr_max``),
    v = A_0(T_M)^{-1} (K_P (q_r - q) - K_P K_D (omega - omega_d) - B_0(T_M)).

Where the extracted text is garbled
-----------------------------------
(10.39)-(10.41) lost their symbols ("d-dot = P-hat xi" is d_hat = P_hat xi). The horizontal
internal model is taken from Appendix C, eq. (10.45)-(10.46) and g_st below (10.46), which give
it completely; "tan_d" is the dead zone tas_d of (10.19). Psi_hat's first entry is fixed to 1;
that is consistent only if F e1 = -G (then F + G Psi has the eigenvalue 0 of Phi(rho) iff
Psi_1 = 1, by the matrix-determinant lemma det(F + G Psi) = det F (1 + Psi F^-1 G)). We build
F as the companion matrix of a Hurwitz polynomial s^n + a_{n-1} s^{n-1} + ... + a_0 and
G = a_0 e_n, which satisfies F e1 = -G, is controllable, and gives the closed form
Psi_rho = (a - c(rho)) / a_0 with c the coefficients of s prod_i (s^2 + Omega_i^2)
(:func:`psi_for_frequencies`).

Departures, each a documented choice
------------------------------------
* omega_d needs q_d', which involves z'' (through u) and is not measured: q_d' is computed
  analytically from the internal-model states (d_hat' is exact) and the measured q' = 1/2 q (x)
  omega, with z'' replaced by a first-order filtered derivative of the measured z'
  (time constant ``tau_zdd``). Dropping omega_d makes the loop diverge.
* Q_d0 uses eps~ = q_d0 = sqrt(1 - q_d1^2 - q_d2^2) by default, the exact inverse kinematics;
  the thesis's constant eps~ is available through ``eps_tilde``.
* K_P, K_D may differ per body axis (the inertias do); the thesis uses scalars.
* ||q_d|| is bounded by ``qd_max`` (the thesis *assumes* ||q_d|| <= K_d m_qd), and
  g M_0 + u by ``thrust_floor`` in D~_1, to keep (10.32) away from its singularity. While
  q_d is clipped the horizontal internal models are frozen (anti-windup) and q_d' is the
  derivative of the clipped q_d (its tangential part), so omega_d stays the rate of q_d.
* The measured quaternion is flipped to q0 >= 0 (same rotation), the hemisphere of Prop. 5.
* ``qd_exact``: D~_1 of (10.32) is evaluated at q_d, not at the measured q. The thesis's D_0 = D_1^{-1}
  inverts the force map at the current attitude; both agree at the equilibrium q = q_d, but with the
  measured q the map from d_hat to q_d feeds the attitude back (d q_d / d q = -1.3 x at the 56 deg a
  -30 % mass plant needs in the sec. 10.4 wind, 0 at hover) and the light plants settle into metre-size
  limit cycles (docs/experiments.md, paper-f, "Robustness over the +-30 % box").
* ``qr_max`` bounds the horizontal part of q_r = q* + q_d (scaled along itself): q* (up to lambda3)
  on top of a q_d near ``qd_max`` would otherwise ask for more than 80 deg of tilt in the start
  transient, where the flapping limits cannot stop the roll.
* Mode ``measured`` (Fig. 10.3): the measured disturbance replaces the internal models,
  u = d_z + k2 (z' + k1 z) and q_d = -D~_1 (d_y, d_x); d' comes from a filtered derivative.

States are advanced with Heun's method (inputs held over the sample), the integrators and
filters exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

from autopilot.control.simple_nominal import NominalParams, invert_torque_kernel, tail_torque_affine
from windlink.elementwise import SCALAR, Num, clip
from windlink.frames import Vec3

MODES = ("adaptive", "measured")


# --- nonlinearities (kernels over floats or arrays, windlink/elementwise.py) -----------------

def sat(s: Num, c: float, ops: Any = SCALAR) -> Num:
    """sat_c(s) = sign(s) min(|s|, c) (eq. 10.15)."""
    return clip(ops, s, -c, c)


def tas(s: Num, d: float, ops: Any = SCALAR) -> Num:
    """Dead zone tas_d(s) = s - sat_d(s) (eq. 10.19): zero for |s| <= d."""
    return s - sat(s, d, ops)


def sigma(s: Num, ops: Any = SCALAR) -> Num:
    """The C^1 saturation function of the nested saturations (10.28-10.29).

    sigma(s) = s for |s| <= 1/2, |sigma| <= 1, sigma(s) = sign(s) for |s| >= 3/2, quadratic
    blend in between: odd, nondecreasing, s sigma(s) > 0 for s != 0 (the properties used in
    [6, App. C.1]).
    """
    a = ops.fabs(s)
    h = a - 0.5
    mag = ops.where(a >= 1.5, 1.0, a - 0.5 * h * h)
    return ops.where(a <= 0.5, s, ops.where(s > 0, mag, -mag))


def sigma_prime(s: float) -> float:
    """d sigma / ds, in [0, 1]."""
    a = abs(s)
    if a <= 0.5:
        return 1.0
    if a >= 1.5:
        return 0.0
    return 1.5 - a


def nested_saturation(
    pos: Sequence[Num], vel: Sequence[Num], eta_x: Num, eta_y: Num, eta_q: Num,
    k: Sequence[float], lam: Sequence[float], ops: Any = SCALAR,
) -> tuple[Num, Num, Num]:
    """q* of (10.28)-(10.29) with Paper F's P_1 = [I; 0] and P_2 = diag(1, -1, 1, 0, ...).

    ``k`` = (K1, K2, K3), ``lam`` = (lambda1, lambda2, lambda3). Rows are ordered (y, x) as in
    the thesis, so q*_1 (roll, moves y) acts on the y chain and q*_2 (pitch, moves -x) on x.
    """
    k1, k2, k3 = k
    l1, l2, l3 = lam
    z2y = pos[1] + l1 * sigma(k1 / l1 * eta_y, ops)
    z2x = pos[0] + l1 * sigma(k1 / l1 * eta_x, ops)
    z3y = vel[1] + l2 * sigma(k2 / l2 * z2y, ops)
    z3x = vel[0] + l2 * sigma(k2 / l2 * z2x, ops)
    return (
        -l3 * sigma(k3 / l3 * z3y, ops),
        l3 * sigma(k3 / l3 * z3x, ops),
        -l3 * sigma(k3 / l3 * eta_q, ops),
    )


def omega_desired(qd1: Num, qd2: Num, dqd1: Num, dqd2: Num, eps_tilde: float = 0.0,
                  ops: Any = SCALAR) -> tuple[Num, Num, Num]:
    """omega_d = Q_d0 q_d' (10.35) for q_d = (q_d1, q_d2, 0).

    ``eps_tilde`` = 0 uses eps~ = q_d0 = sqrt(1 - q_d1^2 - q_d2^2), for which Q_d0 is the exact
    inverse of the kinematics q' = 1/2 (q0 I + S(q)) omega (10.8); a constant eps~ (the
    thesis's choice) is exact only when it equals q_d0.
    """
    eps = eps_tilde if eps_tilde > 0.0 else ops.sqrt(ops.maximum(1e-6, 1.0 - qd1 * qd1 - qd2 * qd2))
    c2 = 2.0 / eps
    return (
        c2 * ((eps * eps + qd1 * qd1) * dqd1 + qd1 * qd2 * dqd2),
        c2 * (qd1 * qd2 * dqd1 + (eps * eps + qd2 * qd2) * dqd2),
        2.0 * (qd2 * dqd1 - qd1 * dqd2),
    )


def desired_attitude(
    fx: Num, fy: Num, dfx: Num, dfy: Num, num: Num, dnum: Num, q0: Num, q3: Num, dq0: Num, dq3: Num,
    ops: Any = SCALAR,
) -> tuple[Num, Num, Num, Num]:
    """q_d = -D~_1 (f_y, f_x) of (10.31)-(10.32) with D~_1 at the desired attitude, and its derivative.

    (f_x, f_y) = K_d d_hat the force to cancel, ``num`` = g M_0 + u > 0 the vertical thrust the
    vertical loop asks for (10.15), (q0, q3) the measured yaw part (only its direction enters), the
    ``d*`` their time derivatives. With cos(theta) and cos^2(theta/2) of (10.32) at q_d, the thrust
    T = num / cos(theta_d) tilted by theta_d gives the horizontal force num tan(theta_d) = ||f||: the
    fixed point of (10.32), in closed form. With R = sqrt(num^2 + ||f||^2),
    sin(theta_d / 2) / ||f|| = 1 / sqrt(2 R (R + num)), so

        q_d1 = -s (q0 f_y - q3 f_x),  q_d2 = s (q3 f_y + q0 f_x),  s = 1 / sqrt(2 R (R + num) (q0^2 + q3^2)),

    which is (10.32)'s s = (1 - 2||q||^2) / (2 (q0^2 + q3^2) num) at ||f|| -> 0 (hover) and has no
    singularity but num = 0.
    """
    r2 = q0 * q0 + q3 * q3
    rf = ops.sqrt(num * num + fx * fx + fy * fy)
    drf = (num * dnum + fx * dfx + fy * dfy) / rf
    s = 1.0 / ops.sqrt(2.0 * rf * (rf + num) * r2)
    ds = s * (-0.5 * (drf / rf + (drf + dnum) / (rf + num)) - (q0 * dq0 + q3 * dq3) / r2)
    qd1 = -s * (q0 * fy - q3 * fx)
    qd2 = s * (q3 * fy + q0 * fx)
    dqd1 = -ds * (q0 * fy - q3 * fx) - s * (dq0 * fy + q0 * dfy - dq3 * fx - q3 * dfx)
    dqd2 = ds * (q3 * fy + q0 * fx) + s * (dq3 * fy + q3 * dfy + dq0 * fx + q0 * dfx)
    return qd1, qd2, dqd1, dqd2


# --- internal-model design -------------------------------------------------------------------

@dataclass(frozen=True)
class InternalModelDesign:
    """(F, G) of the internal models (sec. 10.3): F companion, G = a_0 e_n, F e1 = -G.

    ``a`` = (a_0, ..., a_{n-1}) of the Hurwitz polynomial s^n + a_{n-1} s^{n-1} + ... + a_0.
    """

    a: tuple[float, ...]
    f: tuple[tuple[float, ...], ...]
    g: tuple[float, ...]

    @property
    def n(self) -> int:
        return len(self.a)


def design_internal_model(poles: Sequence[complex]) -> InternalModelDesign:
    """F Hurwitz, (F, G) controllable, F e1 = -G, of dimension n = 2N + 1 (here 5, as in 10.4)."""
    import numpy as np

    n = len(poles)
    if n < 1 or n % 2 != 1:
        raise ValueError(f"internal model poles: {n} given; need an odd number 2N + 1 (5 in sec. 10.4)")
    for p in poles:
        if not complex(p).real < 0.0:
            raise ValueError(f"internal model pole {p!r} is not in the open left half plane (F Hurwitz)")
    coeffs = np.poly(np.asarray(poles, dtype=complex))  # s^n + c1 s^{n-1} + ... + cn
    if np.max(np.abs(coeffs.imag)) > 1e-9 * max(1.0, np.max(np.abs(coeffs.real))):
        raise ValueError("internal model poles must come in complex-conjugate pairs")
    c = coeffs.real
    a = tuple(float(c[n - j]) for j in range(n))  # a_j multiplies s^j
    f = [[0.0] * n for _ in range(n)]
    for i in range(n - 1):
        f[i][i + 1] = 1.0
    for j in range(n):
        f[n - 1][j] = -a[j]
    g = [0.0] * n
    g[n - 1] = a[0]
    return InternalModelDesign(a, tuple(tuple(r) for r in f), tuple(g))


def psi_for_frequencies(design: InternalModelDesign, omegas: Sequence[float]) -> tuple[float, ...]:
    """Psi_rho with eig(F + G Psi_rho) = {0, +-i Omega_1, ..., +-i Omega_N} (Lemma 3.3.1 of [6]).

    Closed form for the companion design: Psi_j = (a_j - c_j) / a_0, c the coefficients of
    s prod (s^2 + Omega_i^2); Psi_0 = 1 since c_0 = 0.
    """
    n = design.n
    if 2 * len(omegas) + 1 != n:
        raise ValueError(f"{len(omegas)} frequencies need an internal model of dimension "
                         f"{2 * len(omegas) + 1}, not {n}")
    poly = [0.0, 1.0]  # s, lowest power first
    for om in omegas:
        w2 = float(om) * float(om)
        new = [0.0] * (len(poly) + 2)
        for i, ci in enumerate(poly):
            new[i] += w2 * ci
            new[i + 2] += ci
        poly = new
    return tuple((design.a[j] - poly[j]) / design.a[0] for j in range(n))


# --- parameters, state, I/O ------------------------------------------------------------------

def _tuple3(v: float | Sequence[float]) -> Vec3:
    if isinstance(v, (int, float)):
        return (float(v), float(v), float(v))
    t = tuple(float(x) for x in v)
    if len(t) != 3:
        raise ValueError(f"expected a number or 3 numbers, got {v!r}")
    return t


@dataclass(frozen=True)
class ImGains:
    """Design parameters of sec. 10.3 (names as in the thesis). Defaults: the ``paper-f`` tuning.

    ``im_poles``: eigenvalues of F (5: the 5-dimensional internal models of sec. 10.4).
    ``c_sat`` (c of sat_c), ``k1, k2`` (vertical stabilizer), ``gamma`` (adaptation gain),
    ``dead_zone`` (d of tas_d), ``dead_zone_gain`` (its weight, 1 in (10.19)),
    ``k3, k4`` (horizontal g_st), ``K_d``, ``K`` = (K1, K2, K3),
    ``lam`` = (lambda1, lambda2, lambda3), ``K_P`` [N m], ``K_D`` [s] (per body axis or scalar),
    ``eps_tilde`` (0: exact eps~ = q_d0), ``tau_zdd`` [s] z'' filter, ``tau_dist`` [s] filter of
    the measured-disturbance derivative, ``qd_max``, ``thrust_floor`` [N], ``psi2_init``,
    ``qd_exact`` (D~_1 at q_d: :func:`desired_attitude`; False: at the measured q, as printed),
    ``qr_max`` (bound on the horizontal part of q_r; None: unbounded).

    Saturation levels (lambda3 0.6, qd_max 0.5, qr_max 0.45) from the box screening of
    docs/experiments.md (paper-f, "Robustness over the +-30 % box"): a -30 % mass plant needs
    ||q_d|| up to 0.469 (56 deg) in the sec. 10.4 wind, and q* the authority of lambda3 for the start.
    """

    im_poles: tuple[float, ...] = (-1.0, -1.0, -1.0, -1.0, -1.0)
    c_sat: float = 0.5
    k1: float = 2.0
    k2: float = 120.0
    gamma: float | tuple[float, ...] = 5.0
    dead_zone: float = 12.0
    dead_zone_gain: float = 5.0
    k3: float = 5.34
    k4: float = 23.2
    K_d: float = 1.0
    K: tuple[float, float, float] = (0.58, 1.244, 0.372)
    lam: tuple[float, float, float] = (1.0, 1.5, 0.6)
    K_P: Vec3 = (120.0, 230.0, 100.0)
    K_D: Vec3 = (0.055, 0.055, 0.08)
    eps_tilde: float = 0.0
    tau_zdd: float = 0.05
    tau_dist: float = 0.05
    qd_max: float = 0.5
    thrust_floor: float = 1.0
    psi2_init: tuple[float, ...] | None = None
    mode: str = "adaptive"
    qd_exact: bool = True
    qr_max: float | None = 0.45

    def __post_init__(self) -> None:
        object.__setattr__(self, "K_P", _tuple3(self.K_P))
        object.__setattr__(self, "K_D", _tuple3(self.K_D))
        if self.mode not in MODES:
            raise ValueError(f"ImGains.mode = {self.mode!r}: allowed {', '.join(MODES)}")
        if not 0.0 < self.c_sat < 1.0:
            raise ValueError(f"ImGains.c_sat = {self.c_sat!r}: allowed range (0, 1)")
        for name in ("k1", "k2", "k3", "k4", "K_d", "tau_zdd", "tau_dist", "dead_zone", "dead_zone_gain",
                     "thrust_floor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"ImGains.{name} = {v!r}: must be a finite number > 0")
        n = len(self.im_poles)
        gam = (self.gamma,) * (n - 1) if isinstance(self.gamma, (int, float)) else tuple(self.gamma)
        if len(gam) != n - 1:
            raise ValueError(
                f"ImGains.gamma has {len(gam)} entries; needs 1 or {n - 1} (one per Psi_2 entry)"
            )
        for i, v in enumerate(gam):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"ImGains.gamma[{i}] = {v!r}: must be >= 0 (0 turns adaptation off)")
        object.__setattr__(self, "gamma", tuple(float(v) for v in gam))
        for name in ("K", "lam", "K_P", "K_D"):
            for i, v in enumerate(getattr(self, name)):
                if not (math.isfinite(v) and v > 0.0):
                    raise ValueError(f"ImGains.{name}[{i}] = {v!r}: must be a finite number > 0")
        if not 0.0 < self.qd_max < 1.0:
            raise ValueError(f"ImGains.qd_max = {self.qd_max!r}: allowed range (0, 1)")
        if self.qr_max is not None and not 0.0 < self.qr_max < 1.0:
            raise ValueError(f"ImGains.qr_max = {self.qr_max!r}: allowed range (0, 1), or None (unbounded)")
        if not 0.0 <= self.eps_tilde < 1.0:
            raise ValueError(f"ImGains.eps_tilde = {self.eps_tilde!r}: allowed [0, 1) (0: exact q_d0)")
        if self.psi2_init is not None and len(self.psi2_init) != n - 1:
            raise ValueError(f"ImGains.psi2_init has {len(self.psi2_init)} entries; needs {n - 1}")

    @property
    def gammas(self) -> tuple[float, ...]:
        """``gamma``, one per Psi_2 entry (as ``__post_init__`` stores it)."""
        g = self.gamma
        return g if isinstance(g, tuple) else (g,) * (len(self.im_poles) - 1)


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the controller sees at one sample (NED / FRD, SI units)."""

    pos: Vec3
    vel: Vec3
    quat: tuple[float, float, float, float]
    rates: Vec3
    disturbance: Vec3 | None = None


@dataclass(frozen=True, slots=True)
class ImState:
    """Controller state xi = (xi, xi_z, Psi_hat_2) of (10.41) plus integrators and filters."""

    xi_z: tuple[float, ...]
    psi2: tuple[float, ...]
    xi_x: tuple[float, ...]
    xi_y: tuple[float, ...]
    eta_x: float = 0.0
    eta_y: float = 0.0
    eta_q: float = 0.0
    vz_f: float = 0.0
    d_f: Vec3 = (0.0, 0.0, 0.0)
    primed: bool = False


@dataclass(frozen=True, slots=True)
class ImOutput:
    """Commands in the plant's order (T_M [N], T_T [N], a [rad], b [rad]) and diagnostics."""

    controls: tuple[float, float, float, float]
    raw: tuple[float, float, float, float]
    saturated: bool
    q_d: tuple[float, float]
    q_r: Vec3
    omega_d: Vec3
    force_hat: Vec3
    psi2: tuple[float, ...] = field(default=())


def _dot(a: Sequence[Num], b: Sequence[Num]) -> Num:
    """sum(a_i b_i), left to right (a kernel: floats or arrays)."""
    acc = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        acc = acc + x * y
    return acc


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


class LawState(NamedTuple):
    """The controller state as the kernel :meth:`ImLaw.step` reads and returns it: floats (one
    vehicle, :class:`ImState`'s fields) or arrays of shape (B,) (a batch)."""

    xi_z: Sequence[Num]
    psi2: Sequence[Num]
    xi_x: Sequence[Num]
    xi_y: Sequence[Num]
    eta_x: Num
    eta_y: Num
    eta_q: Num
    vz_f: Num
    d_f: Sequence[Num]


class LawOutput(NamedTuple):
    """One sample of the control law (kernel :meth:`ImLaw.step`)."""

    controls: tuple[Num, Num, Num, Num]
    raw: tuple[Num, Num, Num, Num]
    saturated: Num
    singular: Num          # A_0(T_M) singular: the torque inversion (10.23) has no solution
    det: Num
    q_d: tuple[Num, Num]
    q_r: tuple[Num, Num, Num]
    omega_d: tuple[Num, Num, Num]
    force_xy: tuple[Num, Num]
    state: LawState        # the state at t + dt


class ImLaw:
    """The control law of sec. 10.3 as one kernel over floats or arrays (windlink/elementwise.py).

    :class:`InternalModelController` calls it with floats; the campaign's batch engine
    (windhover/experiments/paper_f_batched.py) with arrays of shape (B,), one lane per vehicle:
    the same operations in the same order, so a lane is the scalar run bit for bit.
    The internal models use the companion structure of :func:`design_internal_model`
    (rows 0..n-2 of F are shifts, G = a_0 e_n), the exact value of the full products
    (F + G Psi) xi + ... for finite operands: a zero product never changes a sum.
    """

    def __init__(self, nominal: NominalParams, gains: ImGains) -> None:
        self.p = nominal
        self.k = gains
        d = design_internal_model(gains.im_poles)
        self.n = d.n
        self.neg_a = tuple(-v for v in d.a)  # last row of F
        self.a0 = d.a[0]                     # G = a0 e_n
        # F G = a0 F e_n: a0 in row n-2 (the shift), -a_{n-1} a0 in the last row.
        self.fg_last = d.f[d.n - 1][d.n - 1] * d.a[0]
        self.fg_prev = d.f[d.n - 2][d.n - 1] * d.a[0] if d.n > 1 else 0.0
        self.alpha, self.beta = tail_torque_affine(nominal)
        kp, kd = gains.K_P, gains.K_D
        self.kpkd = (kp[0] * kd[0], kp[1] * kd[1], kp[2] * kd[2])
        self.gm0 = nominal.g * nominal.mass

    def im_rhs(self, xi: Sequence[Num], psi: Sequence[Num], drive: Num, extra: Num | None) -> list[Num]:
        """(F + G Psi) xi + drive G + extra F G (10.18, 10.45); ``extra`` None: no F G term."""
        n = self.n
        pxi = _dot(psi, xi)
        last = _dot(self.neg_a, xi) + self.a0 * (pxi + drive)
        out = [xi[i + 1] for i in range(n - 1)]
        if extra is not None:
            if n > 1:
                out[n - 2] = out[n - 2] + self.fg_prev * extra
            last = last + self.fg_last * extra
        out.append(last)
        return out

    def derivs(
        self, xi_z: Sequence[Num], psi2: Sequence[Num], xi_x: Sequence[Num], xi_y: Sequence[Num],
        zeta_z: Num, vz: Num, zeta_x: Num, zeta_y: Num, ops: Any,
    ) -> tuple[list[Num], list[Num], list[Num], list[Num]]:
        """xi_z', Psi_hat_2' (10.18, 10.19), xi_x', xi_y' (10.45)."""
        k = self.k
        psi = (1.0, *psi2)
        dxi_z = self.im_rhs(xi_z, psi, k.k2 * zeta_z, self.p.mass * vz)
        gamma = k.gammas
        dpsi2 = [
            gamma[i] * xi_z[i + 1] * zeta_z - k.dead_zone_gain * tas(psi2[i], k.dead_zone, ops)
            for i in range(len(psi2))
        ]
        dxi_x = self.im_rhs(xi_x, psi, k.k4 * zeta_x, None)
        dxi_y = self.im_rhs(xi_y, psi, k.k4 * zeta_y, None)
        return dxi_z, dpsi2, dxi_x, dxi_y

    def step(
        self, st: LawState, pos: Sequence[Num], vel: Sequence[Num], quat: Sequence[Num],
        rates: Sequence[Num], dist: Sequence[Num] | None, dt: float, integrate: bool = True,
        ops: Any = SCALAR,
    ) -> LawOutput:
        """Commands from the state and the measurement, and the state at t + dt (see the module
        docstring); ``dist`` the measured force (mode ``measured``) or None."""
        p, k = self.p, self.k
        x, y, z = pos[0], pos[1], pos[2]
        vx, vy, vz = vel[0], vel[1], vel[2]
        # The hemisphere q0 >= 0 (same rotation; Prop. 5): times -1 is an exact negation.
        sgn = ops.where(quat[0] < 0.0, -1.0, 1.0)
        q0, q1, q2, q3 = quat[0] * sgn, quat[1] * sgn, quat[2] * sgn, quat[3] * sgn
        wx, wy, wz = rates[0], rates[1], rates[2]
        # Measured attitude rate, q' = 1/2 q (x) (0, omega) (10.8).
        dq0 = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)
        dq1 = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
        dq2 = 0.5 * (q0 * wy - q1 * wz + q3 * wx)
        dq3 = 0.5 * (q0 * wz + q1 * wy - q2 * wx)

        zeta_z = vz + k.k1 * z
        zeta_x = vx + k.k3 * x
        zeta_y = vy + k.k3 * y
        psi = (1.0, *st.psi2)
        zdd = (vz - st.vz_f) / k.tau_zdd  # filtered derivative of the measured z'

        # Vertical stabilizer (10.15, 10.18).
        if dist is not None:
            ddist = tuple((m - f) / k.tau_dist for m, f in zip(dist, st.d_f))
            u = dist[2] + k.k2 * zeta_z
            du = ddist[2] + k.k2 * (zdd + k.k1 * vz)
            fx, fy = dist[0], dist[1]
            dfx, dfy = ddist[0], ddist[1]
        else:
            dxi_z, dpsi2, dxi_x, dxi_y = self.derivs(
                st.xi_z, st.psi2, st.xi_x, st.xi_y, zeta_z, vz, zeta_x, zeta_y, ops)
            u = _dot(psi, st.xi_z) + k.k2 * zeta_z
            du = (_dot(dpsi2, st.xi_z[1:]) + _dot(psi, dxi_z) + k.k2 * (zdd + k.k1 * vz))
            fx = k.K_d * _dot(psi, st.xi_x)
            fy = k.K_d * _dot(psi, st.xi_y)
            dfx = k.K_d * (_dot(dpsi2, st.xi_x[1:]) + _dot(psi, dxi_x))
            dfy = k.K_d * (_dot(dpsi2, st.xi_y[1:]) + _dot(psi, dxi_y))
        sq = 2.0 * (q1 * q1 + q2 * q2)
        den = 1.0 - sat(sq, k.c_sat, ops)
        dsq = ops.where(sq < k.c_sat, 4.0 * (q1 * dq1 + q2 * dq2), 0.0)
        num = self.gm0 + u
        t_c = num / den
        floor = num < k.thrust_floor
        num_s = ops.where(floor, k.thrust_floor, num)
        dnum_s = ops.where(floor, 0.0, du)

        # Desired attitude (10.31-10.32) and its derivative.
        if k.qd_exact:
            qd1, qd2, dqd1, dqd2 = desired_attitude(fx, fy, dfx, dfy, num_s, dnum_s, q0, q3, dq0, dq3, ops)
        else:
            r2 = q0 * q0 + q3 * q3
            s = den / (2.0 * r2 * num_s)
            ds = s * (-dsq / den - dnum_s / num_s - 2.0 * (q0 * dq0 + q3 * dq3) / r2)
            qd1 = -s * (q0 * fy - q3 * fx)
            qd2 = s * (q3 * fy + q0 * fx)
            dqd1 = -ds * (q0 * fy - q3 * fx) - s * (dq0 * fy + q0 * dfy - dq3 * fx - q3 * dfx)
            dqd2 = ds * (q3 * fy + q0 * fx) + s * (dq3 * fy + q3 * dfy + dq0 * fx + q0 * dfx)
        nqd = ops.sqrt(qd1 * qd1 + qd2 * qd2)
        windup = nqd > k.qd_max
        scale = k.qd_max / ops.where(windup, nqd, k.qd_max)   # exactly 1 unless clipped
        qd1, qd2, dqd1, dqd2 = qd1 * scale, qd2 * scale, dqd1 * scale, dqd2 * scale
        # While clipped, q_d = c v/|v| moves only tangentially: its derivative is the tangential part
        # of c v'/|v|. The radial part would be a phantom omega_d (10.35) that the damping term of
        # (10.25) follows, tilting the body away from q_r (docs/experiments.md, paper-f, light plants).
        rad = ops.where(windup, (qd1 * dqd1 + qd2 * dqd2) / (k.qd_max * k.qd_max), 0.0)
        dqd1 = dqd1 - rad * qd1
        dqd2 = dqd2 - rad * qd2
        wdx, wdy, wdz = omega_desired(qd1, qd2, dqd1, dqd2, k.eps_tilde, ops)

        # Nested saturations (10.28-10.29) and the reference quaternion (10.27).
        qs = nested_saturation(pos, vel, st.eta_x, st.eta_y, st.eta_q, k.K, k.lam, ops)
        qr1, qr2, qr3 = qs[0] + qd1, qs[1] + qd2, qs[2]
        if k.qr_max is not None:
            # ||(q_r1, q_r2)|| <= qr_max, along itself (exactly 1 unless clipped); omega_d stays q_d's rate.
            nqr = ops.sqrt(qr1 * qr1 + qr2 * qr2)
            sc_r = k.qr_max / ops.where(nqr > k.qr_max, nqr, k.qr_max)
            qr1, qr2 = qr1 * sc_r, qr2 * sc_r

        # Torque (10.25) and its inversion on the nominal model (10.23).
        kp, kpkd = k.K_P, self.kpkd
        tau = (
            kp[0] * (qr1 - q1) - kpkd[0] * (wx - wdx),
            kp[1] * (qr2 - q2) - kpkd[1] * (wy - wdy),
            kp[2] * (qr3 - q3) - kpkd[2] * (wz - wdz),
        )
        lim = p.limits
        t_m = clip(ops, t_c, lim[0][0], lim[0][1])
        a_cmd, b_cmd, t_t, det, singular = invert_torque_kernel(
            p, self.alpha, self.beta, ops.maximum(t_m, k.thrust_floor), tau, ops)
        raw = (t_c, t_t, a_cmd, b_cmd)
        controls = (
            t_m,
            clip(ops, t_t, lim[1][0], lim[1][1]),
            clip(ops, a_cmd, lim[2][0], lim[2][1]),
            clip(ops, b_cmd, lim[3][0], lim[3][1]),
        )
        saturated = (controls[0] != raw[0]) | (controls[1] != raw[1]) | (controls[2] != raw[2]) \
            | (controls[3] != raw[3])

        # Advance the state: Heun on the internal models and Psi_hat (inputs held).
        xi_z, psi2, xi_x, xi_y, d_f = st.xi_z, st.psi2, st.xi_x, st.xi_y, st.d_f
        if dist is not None:
            a_f = 1.0 - math.exp(-dt / k.tau_dist)
            d_f = tuple(f + a_f * (m - f) for f, m in zip(st.d_f, dist))
        elif integrate:
            h = dt
            p_z = [a + h * b for a, b in zip(xi_z, dxi_z)]
            p_psi = [a + h * b for a, b in zip(psi2, dpsi2)]
            p_x = [a + h * b for a, b in zip(xi_x, dxi_x)]
            p_y = [a + h * b for a, b in zip(xi_y, dxi_y)]
            e_z, e_psi, e_x, e_y = self.derivs(p_z, p_psi, p_x, p_y, zeta_z, vz, zeta_x, zeta_y, ops)
            hh = 0.5 * h
            xi_z = [a + hh * (b + c) for a, b, c in zip(xi_z, dxi_z, e_z)]
            psi2 = [a + hh * (b + c) for a, b, c in zip(psi2, dpsi2, e_psi)]
            # Anti-windup: while ||q_d|| is clipped the horizontal loop is open, so the
            # horizontal internal models are frozen (conditional integration).
            xi_x = [ops.where(windup, a, a + hh * (b + c)) for a, b, c in zip(xi_x, dxi_x, e_x)]
            xi_y = [ops.where(windup, a, a + hh * (b + c)) for a, b, c in zip(xi_y, dxi_y, e_y)]
        dt_i = dt if integrate else 0.0
        new = LawState(
            xi_z, psi2, xi_x, xi_y,
            st.eta_x + dt_i * x, st.eta_y + dt_i * y, st.eta_q + dt_i * q3,
            st.vz_f + (1.0 - math.exp(-dt / k.tau_zdd)) * (vz - st.vz_f),
            d_f,
        )
        return LawOutput(controls, raw, saturated, singular, det, (qd1, qd2), (qr1, qr2, qr3),
                         (wdx, wdy, wdz), (fx, fy), new)


class InternalModelController:
    """The stabilizer of sec. 10.3 around fixed nominal parameters and gains (no mutable state)."""

    def __init__(self, nominal: NominalParams, gains: ImGains | None = None) -> None:
        self.p = nominal
        self.k = gains if gains is not None else ImGains()
        self.design = design_internal_model(self.k.im_poles)
        self.law = ImLaw(nominal, self.k)
        self._g = self.design.g

    def initial_state(self, meas: Measurement | None = None) -> ImState:
        """Zero internal models and Psi_hat_2 = psi2_init (zeros as in sec. 10.4)."""
        n = self.design.n
        zero = (0.0,) * n
        psi2 = tuple(self.k.psi2_init) if self.k.psi2_init is not None else (0.0,) * (n - 1)
        st = ImState(xi_z=zero, psi2=psi2, xi_x=zero, xi_y=zero)
        if meas is not None:
            st = replace(st, vz_f=meas.vel[2], d_f=meas.disturbance or (0.0, 0.0, 0.0), primed=True)
        return st

    def step(self, st: ImState, meas: Measurement, dt: float, integrate: bool = True
             ) -> tuple[ImState, ImOutput]:
        """One sample: commands from the current state and measurement, then the state at t + dt.

        ``integrate`` False holds the internal models, Psi_hat and the integrators (skids on the ground:
        an error that cannot close would wind them up); the filters still run."""
        if not dt > 0.0:
            raise ValueError(f"controller step dt = {dt!r} s: must be > 0")
        k = self.k
        # The measured force (mode measured), else None: ``dist is not None`` is "mode measured" below.
        dist = meas.disturbance if k.mode == "measured" else None
        if k.mode == "measured" and dist is None:
            raise ValueError("mode 'measured' needs Measurement.disturbance (the measured force, N)")
        if not st.primed:
            st = replace(st, vz_f=meas.vel[2], d_f=meas.disturbance or (0.0, 0.0, 0.0), primed=True)
        ls = LawState(st.xi_z, st.psi2, st.xi_x, st.xi_y, st.eta_x, st.eta_y, st.eta_q, st.vz_f, st.d_f)
        o = self.law.step(ls, meas.pos, meas.vel, meas.quat, meas.rates, dist, dt, integrate)
        if o.singular:
            raise ZeroDivisionError(f"torque matrix A_0(T_M) is singular (det = {o.det!r})")
        ns = o.state
        new = ImState(tuple(ns.xi_z), tuple(ns.psi2), tuple(ns.xi_x), tuple(ns.xi_y), ns.eta_x, ns.eta_y,
                      ns.eta_q, ns.vz_f, (ns.d_f[0], ns.d_f[1], ns.d_f[2]), True)
        if dist is not None:
            fz_hat = dist[2]
        else:
            # Estimate of c_u = g M_Delta + d_z: Psi_hat (xi_z + G M_0 z') (chi -> 0 in (10.21)).
            vz = meas.vel[2]
            fz_hat = _dot((1.0, *st.psi2), [xi + gi * self.p.mass * vz for xi, gi in zip(st.xi_z, self._g)])
        out = ImOutput(
            controls=o.controls, raw=o.raw, saturated=bool(o.saturated), q_d=o.q_d, q_r=o.q_r,
            omega_d=o.omega_d, force_hat=(o.force_xy[0], o.force_xy[1], fz_hat), psi2=new.psi2,
        )
        return new, out
