"""Paper F (thesis ch. 10, sec. 10.4; Paper D ch. 8): adaptive internal-model hover in wind.

The experiment (``windhover experiment run paper-f``) is flown through the one control path
(windhover/stack_experiments.py, windhover/direct.py). This module holds its definitions (cases,
perturbation, window) and the campaign engine's scalar loop :func:`simulate` (windhover/campaign.py;
the batched engine, windhover/experiments/paper_f_batched.py, calls the same kernels on arrays: the
control law, the plant's vector field, RK4 and :class:`HoverMetrics`), which is not the one
path yet: the controller of :mod:`autopilot.control.internal_model` runs in-process against
the ``simple`` plant (full force (10.2) and torque (10.9), ``sitl.dynamics.simple``) at the
plant's rate, with ``sitl.integrate.step`` (RK4) and the exosystem force of sec. 10.4 passed as
``Env(force_ned=d(t))``. The controller sees the true position, velocity, quaternion and body
rates (the lab's Vicon gives these at 100 Hz) and, in case ``measured``, the true disturbance.

Cases (Figs 10.3-10.5, plus a baseline):

* ``measured``: disturbance measured, no parameter uncertainty (Fig. 10.3);
* ``adapt_off``: gamma = 0 and Psi_hat_2 starting at zero (Fig. 10.4);
* ``adapt_on``: adaptation on, Psi_hat_2 starting at zero (Fig. 10.5);
* ``pid``: the cascade PID of :mod:`autopilot.control.cascade_pid`, same plant and limits, with
  :data:`PID_GAINS` (tuned by windhover/experiments/paper_f_pid_design.py).

What the thesis leaves open and how it is resolved:

* Wind: rho = (1, 1.5, 0.1, 10) rad/s and w(0) of sec. 10.4, unscaled, as a force from t = 0.
  The ``simple`` airframe is 9.8 kg (twice the 4.9 kg set of [12]) so this is flyable
  (docs/airframes/simple.md).
* "parameter uncertainties up to 30 %": every nonzero physical parameter of the plant (mass,
  inertias, hub positions, hub stiffness, rotor torque coefficients) is multiplied by
  1 + U(-0.3, 0.3), seeded; the controller keeps the unperturbed (nominal) values. Case
  ``measured`` has no perturbation, as in Fig. 10.3.
* The run starts level at rest 20 m above the ground (the reference point; the thesis's
  origin) and lasts 200 s: the slowest wind component (0.1 rad/s) has a 63 s period, so the
  last 30 s are after about three of its periods.
* Divergence: the first time |position error| > 50 m, q0 < 0.05 (overturned) or the
  integrator blows up.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from autopilot.control.cascade_pid import CascadePid, CascadePidGains
from autopilot.control.internal_model import ImGains, InternalModelController, Measurement
from autopilot.control.simple_nominal import NominalParams
from sitl.airframe import apply_overrides, load_airframe
from sitl.dynamics.base import Env, G
from sitl.integrate import BlowUpError, step
from sitl.wind.exosystem import thesis_preset
from windlink.elementwise import SCALAR

NAME = "paper-f"
CASES = ("measured", "adapt_off", "adapt_on", "pid")
AIRFRAME = "simple"
T_END_S = 200.0
WINDOW_S = 30.0
HOVER_ALT_M = 20.0
PERTURBATION = 0.3
DIVERGE_POS_M = 50.0
DIVERGE_Q0 = 0.05

# Plant parameters perturbed in the robustness runs (dotted names of sitl.dynamics.simple.Params).
UNCERTAIN = (
    "body.mass", "body.jxx", "body.jyy", "body.jzz",
    "main_rotor.l_m", "main_rotor.y_m", "main_rotor.h_m", "main_rotor.c_a", "main_rotor.c_b",
    "main_rotor.c_q", "main_rotor.d_q",
    "tail_rotor.l_t", "tail_rotor.h_t", "tail_rotor.c_q", "tail_rotor.d_q",
)

# The tuning used by the experiment (see docs/experiments.md, section paper-f).
ADAPT_GAINS = ImGains()
# The PID baseline: windhover/experiments/paper_f_pid_design.design() (pole placement at a triple
# pole -1.75 1/s, attitude 9.5 rad/s: the fastest with 45 deg of phase margin at the lab's 26 ms
# pose-to-command latency, no actuator saturation in the exosystem); tests/control/test_paper_f_pid.py
# checks the procedure reproduces these numbers.
PID_GAINS = CascadePidGains(kp_xy=9.1875, kd_xy=5.25, ki_xy=5.359375, kp_z=9.1875, kd_z=5.25, ki_z=5.359375,
                            i_max=8.0, tilt_max=0.8, att_wn=(9.5, 9.5, 9.5), att_zeta=(0.8, 0.8, 0.8))


def nominal_from_params(params: Any, limits: tuple[tuple[float, float], ...]) -> NominalParams:
    """The controller's nominal model from the airframe's (unperturbed) parameter set."""
    b, mr, tr = params.body, params.main_rotor, params.tail_rotor
    return NominalParams(
        mass=b.mass, jxx=b.jxx, jyy=b.jyy, jzz=b.jzz,
        l_m=mr.l_m, y_m=mr.y_m, h_m=mr.h_m, l_t=tr.l_t, h_t=tr.h_t,
        c_a=mr.c_a, c_b=mr.c_b, cq_m=mr.c_q, dq_m=mr.d_q, cq_t=tr.c_q, dq_t=tr.d_q,
        limits=tuple(limits),
    )


def perturbation(seed: int, fraction: float = PERTURBATION) -> dict[str, float]:
    """Relative perturbation per uncertain parameter, U(-fraction, fraction), seeded."""
    rng = np.random.default_rng(seed)
    return {name: float(rng.uniform(-fraction, fraction)) for name in UNCERTAIN}


# The box of ``--corners`` campaigns: mass and the principal inertias at +-u, the rest nominal.
CORNER_PARAMS = ("body.mass", "body.jxx", "body.jyy", "body.jzz")
N_CORNERS = 2 ** len(CORNER_PARAMS)


def corner_perturbation(index: int, fraction: float = PERTURBATION) -> dict[str, float]:
    """Vertex ``index`` (0..15) of the box of :data:`CORNER_PARAMS` at +-``fraction``: bit j of
    ``index`` set puts parameter j at +fraction, clear at -fraction; every other parameter of
    :data:`UNCERTAIN` nominal (0)."""
    if not (isinstance(index, int) and 0 <= index < N_CORNERS):
        raise ValueError(f"corner index {index!r}: allowed 0..{N_CORNERS - 1}")
    rel = {name: 0.0 for name in UNCERTAIN}
    for j, name in enumerate(CORNER_PARAMS):
        rel[name] = fraction if index >> j & 1 else -fraction
    return rel


def perturbed_model(nominal_model: Any, rel: dict[str, float]) -> Any:
    """A copy of the plant with each parameter scaled by 1 + rel[name]."""
    from sitl.dynamics.simple import build

    params = nominal_model.params
    over = {}
    for name, r in rel.items():
        group, key = name.split(".")
        over[name] = getattr(getattr(params, group), key) * (1.0 + r)
    p2 = apply_overrides(params, over)

    @dataclass(frozen=True)
    class _H:
        name: str
        rate_hz: float

    return build(p2, _H(nominal_model.name + "-perturbed", nominal_model.rate_hz))


def required_q_d(mass_ratio: float, t_end: float = T_END_S, dt: float = 0.01, wind_scale: float = 1.0) -> float:
    """The largest ||q_d|| = sin(theta / 2) the sec. 10.4 wind asks of a plant of mass ``mass_ratio`` x M_0
    over a flight of ``t_end`` s: the tilt theta that cancels d exactly, tan(theta) = |d_xy| / (r M_0 g + d_z)
    (NED: d_z > 0 pushes down; (10.15) makes g M_0 + u -> g M + d_z). A necessary condition of the
    design, not an outcome: the internal-model path holds the equilibrium only if qd_max >= this value, the
    reference q_r = q* + q_d reaches it only if qr_max >= it, and (10.15) compensates the tilt only while
    2 ||q||^2 < c (Prop. 5's region)."""
    if not (math.isfinite(mass_ratio) and mass_ratio > 0.0):
        raise ValueError(f"required_q_d mass_ratio = {mass_ratio!r}: must be a finite number > 0")
    if not (math.isfinite(t_end) and t_end > 0.0 and math.isfinite(dt) and 0.0 < dt <= t_end):
        raise ValueError(f"required_q_d t_end = {t_end!r} s, dt = {dt!r} s: need 0 < dt <= t_end")
    params = load_airframe(AIRFRAME).params
    wind = thesis_preset(wind_scale)
    d = np.array([wind.force(k * dt) for k in range(int(round(t_end / dt)) + 1)])
    vertical = mass_ratio * params.body.mass * G + d[:, 2]
    if not np.all(vertical > 0.0):
        raise ValueError(f"required_q_d mass_ratio = {mass_ratio!r}: d_z lifts the plant (|d_z| >= M g, "
                         "the singularity of (10.32))")
    theta = np.arctan2(np.hypot(d[:, 0], d[:, 1]), vertical)
    return float(np.max(np.sin(0.5 * theta)))


def controller_for(case: str, nominal: NominalParams, gains: ImGains | None = None,
                   pid_gains: CascadePidGains | None = None) -> Any:
    g = gains if gains is not None else ADAPT_GAINS
    if case == "measured":
        return InternalModelController(nominal, replace(g, mode="measured"))
    if case == "adapt_off":
        return InternalModelController(nominal, replace(g, gamma=0.0, psi2_init=None, mode="adaptive"))
    if case == "adapt_on":
        return InternalModelController(nominal, replace(g, mode="adaptive"))
    if case == "pid":
        return CascadePid(nominal, pid_gains if pid_gains is not None else PID_GAINS)
    raise ValueError(f"paper-f case {case!r}: allowed {', '.join(CASES)}")


def saturated_fraction_of(controls: Any, limits: Sequence[tuple[float, float]]) -> float:
    """The fraction of samples (rows of (T_M, T_T, a, b), a sequence or an array) with a control at or beyond one of its
    limits: what the plant saw of the saturation (the stack's truth log has only the applied
    controls; direct mode counts the controller's clipping, :class:`HoverMetrics`)."""
    u = np.asarray(controls, dtype=float).reshape(-1, len(limits))
    lo = np.array([a for a, _ in limits])
    hi = np.array([b for _, b in limits])
    return float(np.mean(np.any((u <= lo) | (u >= hi), axis=1))) if len(u) else 0.0


class HoverMetrics:
    """The metrics of :func:`simulate`, accumulated step by step: over floats (one vehicle) or
    over arrays of shape (B,) (the batch engine, windhover/experiments/paper_f_batched.py), with
    the primitives ``ops`` (windlink/elementwise.py) and the same operations in the same order.

    ``command`` before each plant step (the applied controls, whether they were clipped),
    ``pose`` after it (q0 and the position error; ``valid`` False for a lane whose step blew up:
    its min q0 keeps the last good value, as the scalar loop stops before updating it).
    """

    def __init__(self, limits: Sequence[tuple[float, float]], zero: Any = 0.0, ops: Any = SCALAR) -> None:
        self.ops = ops
        self.limits = tuple(limits)
        self.min_q0 = zero + 1.0
        self.min_tm = zero + math.inf
        self.sat_steps = zero
        self.limit_violation = zero
        self.sum_sq = [zero, zero, zero]
        self.max_abs = [zero, zero, zero]
        self.win_len = 0

    def command(self, u: Sequence[Any], saturated: Any) -> None:
        mx = self.ops.maximum
        lv = self.limit_violation
        for (lo, hi), v in zip(self.limits, u):
            lv = mx(mx(lv, lo - v), v - hi)
        self.limit_violation = lv
        self.sat_steps = self.sat_steps + saturated
        self.min_tm = self.ops.minimum(self.min_tm, u[0])

    def pose(self, q0: Any, err: Sequence[Any], in_window: bool, valid: Any = True) -> None:
        ops = self.ops
        self.min_q0 = ops.where(valid, ops.minimum(self.min_q0, q0), self.min_q0)
        if in_window:
            self.win_len += 1
            for i in range(3):
                e = err[i]
                self.sum_sq[i] = self.sum_sq[i] + e * e
                self.max_abs[i] = ops.maximum(self.max_abs[i], ops.fabs(e))

    def lanes(self) -> list[Any]:
        """The accumulators, one row each (to select or copy the lanes of a batch)."""
        return [self.min_q0, self.min_tm, self.sat_steps, self.limit_violation, *self.sum_sq, *self.max_abs]

    def set_lanes(self, rows: Sequence[Any]) -> None:
        self.min_q0, self.min_tm, self.sat_steps, self.limit_violation = rows[0], rows[1], rows[2], rows[3]
        self.sum_sq, self.max_abs = list(rows[4:7]), list(rows[7:10])

    @staticmethod
    def result(rows: Sequence[float], win_len: int, steps: int, diverged_at: float | None,
               rel: dict[str, float]) -> dict[str, Any]:
        """The metrics dict of one vehicle from its accumulator values (:meth:`lanes`)."""
        min_tm = float(rows[1])
        m: dict[str, Any] = {
            "min_q0": float(rows[0]),
            "min_TM_N": min_tm if math.isfinite(min_tm) else 0.0,
            "diverged_at_s": diverged_at,
            "saturated_fraction": float(rows[2]) / max(1, steps),
            "limit_violation": max(0.0, float(rows[3])),
            "steps": steps,
            "perturbation": rel,
        }
        if diverged_at is None and win_len:
            m["rms_last30_m"] = {a: math.sqrt(float(rows[4 + i]) / win_len) for i, a in enumerate("xyz")}
            m["max_last30_m"] = {a: float(rows[7 + i]) for i, a in enumerate("xyz")}
        else:
            m["rms_last30_m"] = None
            m["max_last30_m"] = None
        return m


@dataclass
class Run:
    """Time series of one case (decimated for plotting) and its metrics."""

    case: str
    t: list[float]
    pos: list[tuple[float, float, float]]
    q0: list[float]
    controls: list[tuple[float, float, float, float]]
    force: list[tuple[float, float, float]]
    force_hat: list[tuple[float, float, float]]
    psi2: list[tuple[float, ...]]
    metrics: dict[str, Any]


def simulate(
    case: str,
    seed: int = 0,
    t_end: float = T_END_S,
    gains: ImGains | None = None,
    perturb: float | None = None,
    wind_scale: float = 1.0,
    record_every: int = 10,
    control_hz: float | None = None,
    pid_gains: CascadePidGains | None = None,
    rel: dict[str, float] | None = None,
) -> Run:
    """Fly one case; returns the decimated traces and the metrics of the brief.

    ``control_hz``: the controller's rate (default: the plant's); the plant rate must be a whole
    multiple of it and the commands are held in between, as the full stack's 50 Hz tick does
    (windhover/stack_experiments.py, paper-f parity). ``pid_gains``: case ``pid``'s gains (default
    :data:`PID_GAINS`). ``rel``: the relative perturbation to fly instead of the seed's
    (e.g. :func:`corner_perturbation`)."""
    if case not in CASES:
        raise ValueError(f"paper-f case {case!r}: allowed {', '.join(CASES)}")
    if not (math.isfinite(t_end) and t_end > WINDOW_S):
        raise ValueError(f"paper-f t_end = {t_end!r} s: must exceed the {WINDOW_S} s metric window")
    model0 = load_airframe(AIRFRAME)
    nominal = nominal_from_params(model0.params, model0.control_limits)
    frac = (0.0 if case == "measured" else PERTURBATION) if perturb is None else perturb
    if rel is None:
        rel = perturbation(seed, frac) if frac > 0.0 else {}
    plant = perturbed_model(model0, rel) if rel else model0
    ctrl = controller_for(case, nominal, gains, pid_gains)
    wind = thesis_preset(wind_scale)
    dt = 1.0 / plant.rate_hz
    n = int(round(t_end / dt))
    every = 1
    if control_hz is not None:
        ratio = plant.rate_hz / control_hz if control_hz > 0 else math.nan
        every = int(round(ratio)) if math.isfinite(ratio) else 0
        if every < 1 or abs(ratio - every) > 1e-9:
            raise ValueError(f"paper-f control_hz = {control_hz!r}: must divide the plant rate "
                             f"{plant.rate_hz:g} Hz into a whole number of steps")
    ref = (0.0, 0.0, -HOVER_ALT_M)
    x = plant.initial_state((0.0, 0.0, -HOVER_ALT_M), 0.0, landed=False)
    lim = plant.control_limits

    def meas_of(t: float, xs: list[float]) -> Measurement:
        d = wind.force(t) if case == "measured" else None
        return Measurement(
            (xs[0] - ref[0], xs[1] - ref[1], xs[2] - ref[2]), (xs[3], xs[4], xs[5]),
            (xs[6], xs[7], xs[8], xs[9]), (xs[10], xs[11], xs[12]), d,
        )

    st = ctrl.initial_state(meas_of(0.0, x))
    t = 0.0
    rec: dict[str, list[Any]] = {k: [] for k in ("t", "pos", "q0", "u", "d", "dh", "psi2")}
    acc = HoverMetrics(lim)
    diverged_at = None
    t_start = time.perf_counter()
    for k in range(n):
        if k % every == 0:
            st, out = ctrl.step(st, meas_of(t, x), every * dt)
        u = out.controls
        acc.command(u, out.saturated)
        # The force is held over the step at its midpoint value (second-order accurate).
        d = wind.force(t + 0.5 * dt)
        try:
            x = step(plant.rhs, t, x, u, Env(force_ned=d), dt, plant.state_names)
        except BlowUpError as exc:
            diverged_at = exc.t
            break
        t = (k + 1) * dt
        ex, ey, ez = x[0] - ref[0], x[1] - ref[1], x[2] - ref[2]
        q0 = x[6]
        out_of = max(abs(ex), abs(ey), abs(ez)) > DIVERGE_POS_M or q0 < DIVERGE_Q0
        acc.pose(q0, (ex, ey, ez), not out_of and t > t_end - WINDOW_S - 1e-9)
        if out_of:
            diverged_at = t
            break
        if k % record_every == 0:
            rec["t"].append(t)
            rec["pos"].append((ex, ey, ez))
            rec["q0"].append(q0)
            rec["u"].append(tuple(u))
            rec["d"].append(d)
            rec["dh"].append(tuple(out.force_hat))
            rec["psi2"].append(tuple(out.psi2))
    wall = time.perf_counter() - t_start
    metrics = HoverMetrics.result(acc.lanes(), acc.win_len, n, diverged_at, rel)
    metrics["wall_s"] = wall
    return Run(case, rec["t"], rec["pos"], rec["q0"], rec["u"], rec["d"], rec["dh"], rec["psi2"], metrics)
