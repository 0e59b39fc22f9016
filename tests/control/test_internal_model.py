"""The adaptive internal-model stabilizer of Papers D/F (thesis sec. 10.3) and its nominal model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.internal_model import (
    ImGains,
    InternalModelController,
    Measurement,
    design_internal_model,
    desired_attitude,
    nested_saturation,
    omega_desired,
    psi_for_frequencies,
    sigma,
    sigma_prime,
    tas,
)
from autopilot.control.simple_nominal import (
    NominalParams,
    hover_tail_thrust,
    invert_torque,
    torque,
    torque_matrices,
    translational_accel,
)
from windlink.frames import quat_from_euler, quat_mul, rotation_matrix

NOM = NominalParams(
    mass=9.8, jxx=0.2848, jyy=0.5426, jzz=0.5430, l_m=-0.015, y_m=0.0, h_m=0.2943, l_t=0.8715,
    h_t=0.1154, c_a=25.23, c_b=25.23, cq_m=0.004452, dq_m=0.6304, cq_t=0.005066, dq_t=0.008488,
    limits=((0.0, 200.0), (-20.0, 20.0), (-0.25, 0.25), (-0.25, 0.25)),
)


# --- internal-model design (Lemma 3.3.1 of [6], the F e1 = -G pitfall) ------------------------

POLE_SETS = [(-1.0,) * 5, (-0.5, -1.0, -1.5, -2.0, -3.0), (-1 + 1j, -1 - 1j, -2, -2, -4)]


@pytest.mark.parametrize("poles", POLE_SETS)
def test_design_is_hurwitz_controllable_and_fixes_psi1(poles):
    d = design_internal_model(poles)
    f, g = np.array(d.f), np.array(d.g)
    assert np.max(np.linalg.eigvals(f).real) < 0.0
    ctrb = np.column_stack([np.linalg.matrix_power(f, k) @ g for k in range(d.n)])
    assert np.linalg.matrix_rank(ctrb) == d.n
    np.testing.assert_allclose(f[:, 0], -g, atol=1e-12)  # F e1 = -G
    for omegas in ((0.1, 1.0), (1.0, 1.5), (0.7, 10.0)):
        psi = np.array(psi_for_frequencies(d, omegas))
        assert psi[0] == pytest.approx(1.0, abs=1e-12)
        ev = np.linalg.eigvals(f + np.outer(g, psi))
        want = [0.0, *[s * 1j * w for w in omegas for s in (1, -1)]]
        for w in want:  # each wanted eigenvalue is present (they are distinct)
            assert np.min(np.abs(ev - w)) < 1e-5 * max(1.0, max(omegas) ** 2)


def test_zero_eigenvalue_iff_psi1_is_one():
    # Matrix-determinant lemma: with F e1 = -G, det(F + G Psi) = det F (1 - Psi_1).
    d = design_internal_model((-0.5, -1.0, -1.5, -2.0, -3.0))
    f, g = np.array(d.f), np.array(d.g)
    rng = np.random.default_rng(4)
    for _ in range(20):
        psi = rng.normal(size=5)
        det = np.linalg.det(f + np.outer(g, psi))
        assert det == pytest.approx(np.linalg.det(f) * (1.0 - psi[0]), rel=1e-8, abs=1e-9)
        psi[0] = 1.0
        assert abs(np.linalg.det(f + np.outer(g, psi))) < 1e-9


def test_design_rejects_bad_poles():
    with pytest.raises(ValueError, match="open left half plane"):
        design_internal_model((-1.0, -1.0, 0.5, -1.0, -1.0))
    with pytest.raises(ValueError, match="odd number"):
        design_internal_model((-1.0, -1.0))
    with pytest.raises(ValueError, match="conjugate"):
        design_internal_model((-1 + 1j, -1.0, -1.0))


def _vertical_loop(poles, k1, k2, psi, mass, m0):
    """Linearised vertical closed loop (z, z', xi_z) of (10.7), (10.15), (10.18), psi_c^z = 1."""
    d = design_internal_model(poles)
    f, g = np.array(d.f), np.array(d.g)
    n = d.n
    a = np.zeros((n + 2, n + 2))
    a[0, 1] = 1.0
    urow = np.zeros(n + 2)
    urow[2:] = psi
    urow[1] += k2
    urow[0] += k2 * k1
    a[1, :] = -urow / mass
    a[2:, 2:] = f + np.outer(g, psi)
    a[2:, 1] += k2 * g + f @ g * m0
    a[2:, 0] += k2 * k1 * g
    return a


def test_vertical_closed_loop_hurwitz_needs_large_k2():
    """App. A: A is Hurwitz for k2 > k2*; the default gains satisfy it under +-30 % mass."""
    gains = ImGains()
    d = design_internal_model(gains.im_poles)
    for omegas in ((0.1, 1.0), (1.0, 1.5)):
        psi = np.array(psi_for_frequencies(d, omegas))
        for m in (0.7 * NOM.mass, NOM.mass, 1.3 * NOM.mass):
            ev = np.linalg.eigvals(_vertical_loop(gains.im_poles, gains.k1, gains.k2, psi, m, NOM.mass))
            assert np.max(ev.real) < -0.1
        ev = np.linalg.eigvals(_vertical_loop(gains.im_poles, gains.k1, 10.0, psi, NOM.mass, NOM.mass))
        assert np.max(ev.real) > 0.0  # k2 below k2*: the psi G M z' term wins


# --- nested saturations (10.28-10.29) ------------------------------------------------------

def test_sigma_is_a_saturation_function():
    s = np.linspace(-4, 4, 2001)
    v = np.array([sigma(x) for x in s])
    assert np.all(np.abs(v) <= 1.0)
    assert np.all(np.diff(v) >= -1e-15)
    np.testing.assert_allclose([sigma(-x) for x in s], -v)
    inside = np.abs(s) <= 0.5
    np.testing.assert_array_equal(v[inside], s[inside])
    assert np.all(s[s != 0] * v[s != 0] > 0)
    h = 1e-6
    for x in (-1.2, -0.7, 0.3, 0.9, 1.4, 2.0):
        fd = (sigma(x + h) - sigma(x - h)) / (2 * h)
        assert sigma_prime(x) == pytest.approx(fd, abs=1e-6)
    assert tas(0.5, 1.0) == 0.0 and tas(1.5, 1.0) == pytest.approx(0.5)
    assert tas(-3.0, 1.0) == pytest.approx(-2.0)


def test_nested_saturation_bounds_linear_region_and_signs():
    k, lam = (0.5, 1.2, 0.4), (1.0, 1.5, 0.3)
    rng = np.random.default_rng(1)
    for _ in range(300):
        pos = tuple(rng.normal(scale=50.0, size=3))
        vel = tuple(rng.normal(scale=20.0, size=3))
        eta = rng.normal(scale=100.0, size=3)
        qs = nested_saturation(pos, vel, *eta, k, lam)
        assert max(abs(v) for v in qs) <= lam[2] + 1e-12  # ||q*||_inf <= lambda_3
        neg = nested_saturation(tuple(-p for p in pos), tuple(-v for v in vel), *(-eta), k, lam)
        np.testing.assert_allclose(neg, [-v for v in qs])  # odd
    # Small signals: the linear cascade q1* = -K3 (y' + K2 (y + K1 eta_y)), q2* = +K3 (x' + ...).
    pos, vel, eta = (0.01, -0.02, 0.0), (0.005, 0.01, 0.0), (0.02, -0.01, 0.03)
    qs = nested_saturation(pos, vel, *eta, k, lam)
    assert qs[0] == pytest.approx(-k[2] * (vel[1] + k[1] * (pos[1] + k[0] * eta[1])), rel=1e-12)
    assert qs[1] == pytest.approx(k[2] * (vel[0] + k[1] * (pos[0] + k[0] * eta[0])), rel=1e-12)
    assert qs[2] == pytest.approx(-k[2] * eta[2], rel=1e-12)


# --- nominal model and torque inversion (10.10, 10.23) --------------------------------------

def test_torque_inversion_exact_on_nominal_model():
    rng = np.random.default_rng(7)
    for _ in range(200):
        t_m = rng.uniform(20.0, 200.0)
        v = (rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25), rng.uniform(-20.0, 20.0))
        tau = torque(NOM, t_m, v)
        np.testing.assert_allclose(invert_torque(NOM, t_m, tau), v, rtol=1e-10, atol=1e-12)


def test_torque_matrices_match_r_cross_f_and_the_full_plant_near_trim():
    """A_0, B_0 against an independent r x F + rotor-moment computation and sitl's full (10.9)."""
    from sitl.airframe import load_airframe
    from sitl.dynamics.simple import rotor_forces_torques

    plant = load_airframe("simple")
    t_m, t_t0 = 96.0, hover_tail_thrust(NOM)
    a_mat, b_vec = torque_matrices(NOM, t_m)
    r_m = np.array([NOM.l_m, NOM.y_m, -NOM.h_m])
    r_t = np.array([-NOM.l_t, 0.0, -NOM.h_t])
    for a, b in ((0.0, 0.0), (0.01, -0.02), (-0.03, 0.015)):
        qm = NOM.cq_m * t_m ** 1.5 + NOM.dq_m
        qt = NOM.cq_t * t_t0 ** 1.5 + NOM.dq_t
        f_m = np.array([-t_m * a, t_m * b, -t_m])  # small-angle (10.3)
        ref = np.cross(r_m, f_m) + np.cross(r_t, [0.0, -t_t0, 0.0]) + np.array(
            [NOM.c_b * b - qm * a, NOM.c_a * a + qm * b - qt, -qm]
        )
        got = np.array(a_mat) @ [a, b, t_t0] + np.array(b_vec)
        np.testing.assert_allclose(got, ref, atol=1e-9)
        _, full, _, _ = rotor_forces_torques((t_m, t_t0, a, b), plant.params)
        # The plant keeps sin/cos: the difference is second order in the tilt.
        assert np.max(np.abs(got - np.array(full))) < 5.0 * t_m * max(a * a, b * b) + 1e-9


def test_translational_accel_is_rotated_simplified_force():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = quat_from_euler(*rng.uniform(-0.5, 0.5, size=3))
        t_m = rng.uniform(50, 150)
        d = rng.normal(scale=20, size=3)
        r = np.array(rotation_matrix(q))
        want = (r @ [0, 0, -t_m] + [0, 0, NOM.mass * NOM.g] + d) / NOM.mass  # (10.1) with (10.4)
        np.testing.assert_allclose(translational_accel(NOM, q, t_m, d), want, atol=1e-12)


def test_nominal_params_errors_name_the_field():
    import dataclasses

    with pytest.raises(ValueError, match="NominalParams.mass"):
        dataclasses.replace(NOM, mass=-1.0)
    with pytest.raises(ValueError, match="torque_model"):
        dataclasses.replace(NOM, torque_model="exact")
    with pytest.raises(ValueError, match=r"limits\[a\]"):
        dataclasses.replace(NOM, limits=((0, 200), (-20, 20), (0.3, -0.3), (-0.25, 0.25)))
    with pytest.raises(ValueError, match="c_sat"):
        ImGains(c_sat=1.5)
    with pytest.raises(ValueError, match=r"gamma\[2\]"):
        ImGains(gamma=(1.0, 1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="disturbance"):
        ctrl = InternalModelController(NOM, ImGains(mode="measured"))
        m = Measurement((0, 0, 0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0))
        ctrl.step(ctrl.initial_state(), m, 0.01)


# --- omega_d (10.35) --------------------------------------------------------------------------

def test_omega_d_is_the_exact_inverse_kinematics_with_eps_qd0():
    rng = np.random.default_rng(5)
    for _ in range(50):
        qd1, qd2 = rng.uniform(-0.4, 0.4, size=2)
        dqd1, dqd2 = rng.normal(size=2)
        w = omega_desired(qd1, qd2, dqd1, dqd2)
        q = (math.sqrt(1 - qd1 ** 2 - qd2 ** 2), qd1, qd2, 0.0)
        qdot = 0.5 * np.array(quat_mul(q, (0.0, *w)))  # (10.8)
        np.testing.assert_allclose(qdot[1:], [dqd1, dqd2, 0.0], atol=1e-12)
        # The thesis's constant eps~ is exact only when it equals q_d0.
        w_c = omega_desired(qd1, qd2, dqd1, dqd2, eps_tilde=0.99)
        if abs(q[0] - 0.99) > 0.02:
            assert np.max(np.abs(np.array(w_c) - w)) > 1e-4


# --- q_d (10.31-10.32) with D~_1 at the desired attitude (ImGains.qd_exact) -----------------

def _printed_qd(fx: float, fy: float, num: float, q: tuple[float, float, float, float]) -> tuple[float, float]:
    """(10.32) as printed: D~_1 at the attitude q (c = 0.5 not reached here)."""
    q0, q1, q2, q3 = q
    s = (1.0 - 2.0 * (q1 * q1 + q2 * q2)) / (2.0 * (q0 * q0 + q3 * q3) * num)
    return -s * (q0 * fy - q3 * fx), s * (q3 * fy + q0 * fx)


def test_desired_attitude_is_the_fixed_point_of_the_printed_form():
    # At q = (q_d, with the measured yaw direction) the printed (10.32) returns q_d itself: the two forms
    # agree at the equilibrium, whatever the yaw; the measured attitude only enters by its yaw.
    rng = np.random.default_rng(11)
    for _ in range(200):
        fx, fy = rng.uniform(-60.0, 60.0, size=2)
        num = rng.uniform(30.0, 130.0)
        psi = rng.uniform(-math.pi, math.pi)
        e0, e3 = math.cos(psi / 2), math.sin(psi / 2)
        qd1, qd2, _, _ = desired_attitude(fx, fy, 0.0, 0.0, num, 0.0, 0.9 * e0, 0.9 * e3, 0.0, 0.0)
        rr = math.sqrt(1.0 - qd1 * qd1 - qd2 * qd2)
        np.testing.assert_allclose(_printed_qd(fx, fy, num, (rr * e0, qd1, qd2, rr * e3)), (qd1, qd2),
                                   rtol=1e-12, atol=1e-14)


def test_desired_attitude_tilts_the_thrust_onto_the_force():
    # Level yaw: the thrust T = num / cos(theta_d) along -z of the body at q_d (rotation matrix, not the
    # formula) has vertical part num and horizontal part -(f_x, f_y): the estimated force is cancelled.
    rng = np.random.default_rng(12)
    for _ in range(200):
        fx, fy = rng.uniform(-60.0, 60.0, size=2)
        num = rng.uniform(30.0, 130.0)
        qd1, qd2, _, _ = desired_attitude(fx, fy, 0.0, 0.0, num, 0.0, 1.0, 0.0, 0.0, 0.0)
        q = (math.sqrt(1.0 - qd1 * qd1 - qd2 * qd2), qd1, qd2, 0.0)
        r = np.array(rotation_matrix(q))
        thrust = num / (1.0 - 2.0 * (qd1 * qd1 + qd2 * qd2))
        f_ned = r @ np.array([0.0, 0.0, -thrust])
        np.testing.assert_allclose(f_ned, (-fx, -fy, -num), rtol=1e-10, atol=1e-9)
    # At hover (small force) the printed form at the level attitude gives the same q_d to first order.
    qd = desired_attitude(0.3, -0.2, 0.0, 0.0, 96.0, 0.0, 1.0, 0.0, 0.0, 0.0)[:2]
    np.testing.assert_allclose(qd, _printed_qd(0.3, -0.2, 96.0, (1.0, 0.0, 0.0, 0.0)), rtol=1e-5)


def test_desired_attitude_derivative_matches_finite_differences():
    # q_d' (for omega_d, 10.35) against central differences along a smooth path of every input.
    def path(t: float) -> tuple[float, ...]:
        psi = 0.7 * math.sin(0.9 * t)
        return (40.0 * math.sin(1.3 * t), -50.0 * math.cos(0.8 * t), 70.0 + 25.0 * math.sin(2.1 * t),
                math.cos(psi / 2) * 0.95, math.sin(psi / 2) * 0.95)

    h = 1e-6
    for t in np.linspace(0.0, 6.0, 25):
        fx, fy, num, q0, q3 = path(t)
        d = [(a - b) / (2 * h) for a, b in zip(path(t + h), path(t - h))]
        out = desired_attitude(fx, fy, d[0], d[1], num, d[2], q0, q3, d[3], d[4])
        fd = [(a - b) / (2 * h) for a, b in zip(
            desired_attitude(*path(t + h)[:2], 0.0, 0.0, path(t + h)[2], 0.0, *path(t + h)[3:], 0.0, 0.0)[:2],
            desired_attitude(*path(t - h)[:2], 0.0, 0.0, path(t - h)[2], 0.0, *path(t - h)[3:], 0.0, 0.0)[:2])]
        np.testing.assert_allclose(out[2:], fd, rtol=1e-5, atol=1e-7)


def test_reference_attitude_is_bounded_by_qr_max():
    # Far off the reference with a large estimated force, q* (up to lambda3) + q_d would exceed qr_max.
    g = ImGains()
    ctrl = InternalModelController(NOM, g)
    st = ctrl.initial_state()
    st = type(st)(st.xi_z, st.psi2, (60.0,) + st.xi_x[1:], (-60.0,) + st.xi_y[1:])
    m = Measurement((-30.0, 30.0, 0.0), (-5.0, 5.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    _, out = ctrl.step(st, m, 0.01)
    assert g.qr_max is not None
    assert math.hypot(out.q_r[0], out.q_r[1]) == pytest.approx(g.qr_max, rel=1e-12)
    _, free = InternalModelController(NOM, ImGains(qr_max=None)).step(st, m, 0.01)
    assert math.hypot(free.q_r[0], free.q_r[1]) > g.qr_max + 0.03


# --- the internal model reproduces a sinusoidal disturbance (10.16-10.19) ---------------------

def _vertical_run(gamma: float, t_end: float = 240.0, dt: float = 0.01):
    """Level hover, true mass 12 % above nominal, d_z = two sinusoids; z'' of (10.7)."""
    mass = 1.12 * NOM.mass
    om = (0.6, 1.3)
    ctrl = InternalModelController(NOM, ImGains(gamma=gamma))
    st = ctrl.initial_state()
    z = vz = 0.0
    log = []
    for k in range(int(t_end / dt)):
        t = k * dt
        dz = 6.0 * math.cos(om[0] * t + 0.3) + 3.0 * math.cos(om[1] * t - 1.0)
        m = Measurement((0.0, 0.0, z), (0.0, 0.0, vz), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        st, out = ctrl.step(st, m, dt)
        acc = NOM.g - out.controls[0] / mass + dz / mass
        # Semi-implicit Euler on the double integrator (dt = 10 ms, the slowest mode is ~1 s).
        vz += dt * acc
        z += dt * vz
        c_u = (mass - NOM.mass) * NOM.g + dz  # (10.16)
        log.append((t, z, out.force_hat[2], c_u))
    return ctrl, st, np.array(log), om


def test_internal_model_reproduces_sinusoidal_disturbance():
    ctrl, st, log, om = _vertical_run(gamma=20.0)
    last = log[log[:, 0] > log[-1, 0] - 40.0]
    amp = 9.0 + (0.12 * NOM.mass * NOM.g)
    err = np.sqrt(np.mean((last[:, 2] - last[:, 3]) ** 2))
    assert err < 0.02 * amp  # the estimate of c_u = g M_Delta + d_z converges
    assert np.max(np.abs(last[:, 1])) < 2e-3  # z -> 0 (it is exponentially stable)
    # Psi_hat approaches Psi_rho (from 0, at distance |Psi_2,rho| ~ 15): F + G Psi_hat has
    # eigenvalues near 0 and +-i Omega_i.
    psi_rho = np.array(psi_for_frequencies(ctrl.design, om))
    assert np.max(np.abs(np.array(st.psi2) - psi_rho[1:])) < 0.05 * np.linalg.norm(psi_rho[1:])
    f, g = np.array(ctrl.design.f), np.array(ctrl.design.g)
    ev = np.linalg.eigvals(f + np.outer(g, [1.0, *st.psi2]))
    for w in (0.0, *om):
        assert np.min(np.abs(ev - 1j * w)) < 0.15
    # Without adaptation (Psi_hat_2 = 0, gamma = 0) the 5-dim model holds only the constant.
    _, _, log0, _ = _vertical_run(gamma=0.0, t_end=120.0)
    last0 = log0[log0[:, 0] > log0[-1, 0] - 40.0]
    err0 = np.sqrt(np.mean((last0[:, 2] - last0[:, 3]) ** 2))
    assert err0 > 5.0 * err
