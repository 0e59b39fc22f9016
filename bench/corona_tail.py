"""Cost of the Corona's tail-rotor quadrature: the plant against the closed-form tail, in one process.

The baseline is sitl/dynamics/corona.py of git revision ``--rev`` (default 9a45fc0, the last one whose tail
rotor was the closed-form blade element and momentum solution), loaded from git as its own module beside the
current one and built from the same airframe parameters (the tail's new blade-element fields dropped). Both are
trimmed in a 5 m/s forward flight; then the right-hand side and the RK4 step (sitl.integrate.step) are timed
alternately, best of ``--repeat`` rounds, and reported as the ratio new / old (docs/airframes/corona.md "Numbers").

    python bench/corona_tail.py [--rev REV] [--repeat 7] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import timeit
from collections.abc import Callable
from typing import Any

# bench/sitl.py would shadow the sitl package when this file runs as a script.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

from sitl.airframe import load_airframe  # noqa: E402
from sitl.dynamics.base import Env  # noqa: E402
from sitl.integrate import step  # noqa: E402
from sitl.trim import solve_trim  # noqa: E402

REPO = os.path.dirname(_HERE)


def old_model(rev: str, new: Any) -> Any:
    """The Corona of revision ``rev`` built from the current model's parameters."""
    src = subprocess.run(["git", "-C", REPO, "show", f"{rev}:sitl/dynamics/corona.py"], check=True,
                         capture_output=True, text=True).stdout
    with tempfile.NamedTemporaryFile("w", suffix="_corona_old.py", delete=False) as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location("corona_old", f.name)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["corona_old"] = mod          # dataclasses look their module up while the class is made
    spec.loader.exec_module(mod)
    os.unlink(f.name)
    p = new.params

    def conv(obj: object, cls: type) -> object:
        names = {fl.name for fl in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in dataclasses.asdict(obj).items() if k in names})  # type: ignore[call-overload]

    params = mod.Params(
        conv(p.body, mod.BodyParams), conv(p.main_rotor, mod.MainRotorParams), conv(p.flybar, mod.FlybarParams),
        conv(p.tail_rotor, mod.TailRotorParams), conv(p.drive, mod.DriveParams), conv(p.servo, mod.ServoParams),
        conv(p.fuselage, mod.FuselageParams), p.ground)
    return mod.CoronaModel(params, f"corona@{rev}", new.rate_hz)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="9a45fc0")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    new = load_airframe("corona")
    old = old_model(a.rev, new)
    cases: dict[str, tuple[Any, list[float], list[float]]] = {}
    for tag, m in (("old", old), ("new", new)):
        tr = solve_trim(m, speed=5.0)
        cases[tag] = (m.rhs, list(tr.state), list(tr.u))
    env, n = Env(), 200
    best: dict[str, float] = {}

    def timed(fn: Callable[[], object]) -> float:
        return timeit.timeit(fn, number=n) / n

    for _ in range(a.repeat):
        for tag, (f, x, u) in cases.items():
            t_rhs = timed(functools.partial(f, 0.0, x, u, env))
            t_step = timed(functools.partial(step, f, 0.0, x, u, env, 0.005))
            best[f"{tag}_rhs_us"] = min(best.get(f"{tag}_rhs_us", 1e9), 1e6 * t_rhs)
            best[f"{tag}_step_us"] = min(best.get(f"{tag}_step_us", 1e9), 1e6 * t_step)
    best["rhs_ratio"] = best["new_rhs_us"] / best["old_rhs_us"]
    best["step_ratio"] = best["new_step_us"] / best["old_step_us"]
    if a.json:
        print(json.dumps({k: round(v, 3) for k, v in best.items()}))
    else:
        for k in ("rhs", "step"):
            print(f"{k:4s} old {best[f'old_{k}_us']:.1f} us  new {best[f'new_{k}_us']:.1f} us  "
                  f"ratio {best[f'{k}_ratio']:.2f}")


if __name__ == "__main__":
    main()
