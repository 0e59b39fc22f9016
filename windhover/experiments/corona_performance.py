"""The Corona plant's performance numbers of docs/airframes/corona.md "Numbers", measured on the plant itself.

* :func:`hover_modes`: eigenvalues of the plant linearised about its still-air hover trim (central
  differences of ``model.rhs`` in every state, controls held at trim), each named by the states that carry
  most of its eigenvector;
* :func:`max_climb`: the fastest vertical climb that trims within the control limits (bisection on the
  climb rate of ``sitl.trim.solve_trim`` at a 90 deg flight path);
* :func:`static_thrust`: full throttle with the body held still (rigid-body states pinned, no ground effect),
  the tail pitch servoed to zero yaw moment, run to a steady rotor speed.

    python -m windhover.experiments.corona_performance [--json]
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np

AIRFRAME = "corona"


def hover_modes(model: Any | None = None) -> list[dict[str, Any]]:
    """Eigenvalues (1/s) of the hover trim's Jacobian, with the three states of largest eigenvector share.

    The quaternion's norm direction, the position and the heading give (near-)zero eigenvalues: they are
    dropped (|lambda| < 1e-6)."""
    from sitl.airframe import load_airframe
    from sitl.dynamics.base import Env
    from sitl.trim import solve_trim

    m = model if model is not None else load_airframe(AIRFRAME)
    tr = solve_trim(m)
    x0, u, env = np.array(tr.state, dtype=float), list(tr.u), Env()
    n = x0.size
    jac = np.empty((n, n))
    for j in range(n):
        h = 1e-6 * max(1.0, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        jac[:, j] = (np.array(m.rhs(0.0, xp.tolist(), u, env)) - np.array(m.rhs(0.0, xm.tolist(), u, env))) / (2 * h)
    lam, vec = np.linalg.eig(jac)
    out = []
    for k in np.argsort(lam.real):
        if abs(lam[k]) < 1e-6 or lam[k].imag < 0.0:
            continue
        share = np.abs(vec[:, k])
        top = [m.state_names[i] for i in np.argsort(share)[::-1][:3]]
        out.append({"real": float(lam[k].real), "imag": float(lam[k].imag), "states": top})
    return out


def max_climb(model: Any | None = None, hi: float = 8.0, tol: float = 0.01) -> dict[str, float]:
    """The largest vertical climb rate (m/s) with a trim inside the control limits, and that trim."""
    from sitl.airframe import load_airframe
    from sitl.trim import TrimError, solve_trim

    m = model if model is not None else load_airframe(AIRFRAME)
    lo, best = 0.0, solve_trim(m)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        try:
            best, lo = solve_trim(m, speed=mid, flight_path=math.pi / 2), mid
        except TrimError:
            hi = mid
    return {"climb_m_s": lo, "throttle": best.u[0], "rotor_speed_rad_s": best.outputs["rotor_speed_rad_s"],
            "tail_pitch_deg": math.degrees(best.u[3])}


def static_thrust(model: Any | None = None, seconds: float = 4.0) -> dict[str, float]:
    """Full throttle, body held level and still: thrust / weight, rotor speed, current and supply power."""
    from sitl.airframe import load_airframe
    from sitl.dynamics.base import N_RIGID, Env
    from sitl.integrate import step
    from sitl.trim import solve_trim

    m = model if model is not None else load_airframe(AIRFRAME)
    tr = solve_trim(m)
    x, env = list(tr.state), Env()
    pinned = [*x[:6], 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    u = [1.0, 0.0, 0.0, tr.u[3]]
    dt = 1.0 / m.rate_hz
    o: dict[str, float] = {}
    for k in range(int(round(seconds / dt))):
        x = [*pinned, *x[N_RIGID:]]
        o = m.outputs(0.0, x, u, env)
        # The tail pitch that cancels the yaw moment (a held body would not care; the drive does): an integral
        # loop well below the tail servo's 38 rad/s, inside the pitch limits.
        lo, hi = m.control_limits[3]
        u[3] = min(hi, max(lo, u[3] + 0.02 * (o["yaw_reaction_Nm"] + o["yaw_moment_tail_Nm"])))
        x = step(m.rhs, k * dt, x, u, env, dt, m.state_names)
    x = [*pinned, *x[N_RIGID:]]
    o = m.outputs(0.0, x, u, env)
    return {"thrust_over_weight": o["thrust_main_N"] / o["weight_N"], "rotor_speed_rad_s": o["rotor_speed_rad_s"],
            "current_A": o["motor_current_A"], "supply_power_W": o["supply_power_W"],
            "tail_pitch_deg": math.degrees(u[3])}


def main(argv: list[str]) -> None:
    res: dict[str, Any] = {"hover_modes": hover_modes(), "max_climb": max_climb(), "static_thrust": static_thrust()}
    if "--json" in argv:
        print(json.dumps(res, indent=2))
        return
    for mode in res["hover_modes"]:
        im = f" +- {mode['imag']:.2f} j" if mode["imag"] > 0 else ""
        print(f"{mode['real']:9.3f}{im:14s}  {', '.join(mode['states'])}")
    print("max climb", json.dumps(res["max_climb"]))
    print("static thrust", json.dumps(res["static_thrust"]))


if __name__ == "__main__":
    main(sys.argv[1:])
