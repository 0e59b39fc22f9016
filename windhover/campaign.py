"""Monte-Carlo campaigns: one scenario flown many times under parameter uncertainty.

A campaign is a :class:`CampaignSpec` (scenario, controller, airframe, uncertainty, runs,
base seed, duration). Run ``i`` uses ``seed = base_seed + i``: that seed draws every plant
parameter of the scenario's perturbation set uniformly in ``+-uncertainty`` (relative) and,
where the scenario has random wind, the wind. The scenario ``paper-f`` is the robustness test
of thesis sec. 10.4 ("parameter uncertainties up to 30 %", Figs 10.4-10.5) in direct mode on the
``simple`` airframe with the exosystem wind (10.12)-(10.13), whose wind is deterministic.

Results live in a campaign directory::

    DIR/manifest.json        what the directory is for (scenario, uncertainty, ...)
    DIR/runs/000017.json     one file per run, written atomically (tmp file + rename)
    DIR/summary.json         the summary statistics of the last invocation

so a killed campaign resumes where it stopped (runs already on disk are not flown again) and
a directory made for another scenario, controller, airframe, uncertainty, base seed or
duration is refused instead of mixed into.

Execution: a local process pool (``workers``, default ``os.cpu_count()``), or a Dask
distributed scheduler (``scheduler="dask://HOST:PORT"``, optional extra ``windhover[dask]``).
Runs are grouped into chunks; for the internal-model cases a chunk is flown as one
numpy-vectorised batch (:mod:`windhover.experiments.paper_f_batched`: the scalar path's kernels called
on arrays), bit-for-bit the scalar direct-mode arithmetic where numpy's sin/cos are libm's; every run record is the same
whatever the chunking, the worker or the engine. The parent process alone writes files, so
Dask workers on other machines need no shared file system.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from windhover.stack_experiments import CAMPAIGNS, CampaignDef

MANIFEST_FILE = "manifest.json"
SUMMARY_FILE = "summary.json"
RUNS_DIR = "runs"
FORMAT = 1
KIND = "windhover-campaign"
MAX_UNCERTAINTY = 0.9  # 1 - 0.9 keeps every perturbed parameter inside its airframe range
PERCENTILES = (5, 25, 50, 75, 95)
ENGINES = ("auto", "batched", "scalar")
# Fields of the spec that define what a campaign directory holds (runs may grow).
IDENTITY = ("scenario", "controller", "airframe", "uncertainty", "base_seed", "t_end_s", "corners")
# The value of an identity field in a manifest written before the field existed.
IDENTITY_DEFAULTS: dict[str, Any] = {"corners": False}


class CampaignError(ValueError):
    """Bad campaign input; the message names the field, the value and what is allowed."""


class CampaignDirError(CampaignError):
    """The output directory belongs to another campaign (or to nothing we wrote)."""


# The campaigns are declared with their experiments (windhover/stack_experiments.py): one definition of a
# scenario, its cases (a campaign's controllers) and its metrics, read by direct mode, the stack and here.
SCENARIOS: dict[str, CampaignDef] = CAMPAIGNS


def scenario_names() -> list[str]:
    return sorted(SCENARIOS)


def get_scenario(name: str) -> CampaignDef:
    if name not in SCENARIOS:
        raise CampaignError(
            f"scenario {name!r} is not known; valid scenarios: {', '.join(scenario_names())}"
        )
    return SCENARIOS[name]


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign flies. Run ``i`` has seed ``base_seed + i``."""

    scenario: str = "paper-f"
    controller: str = ""
    airframe: str = ""
    uncertainty: float = 0.3
    runs: int = 100
    base_seed: int = 0
    t_end_s: float = 0.0
    # paper-f only: run i flies vertex i of the +-uncertainty box of mass, J_xx, J_yy, J_zz
    # (paper_f.corner_perturbation), every other parameter nominal; 16 runs.
    corners: bool = False

    def __post_init__(self) -> None:
        sc = get_scenario(self.scenario)
        if self.corners and sc.name != "paper-f":
            raise CampaignError(f"corners: scenario {sc.name!r} has no corner campaign (paper-f only)")
        if self.corners and self.runs != 16:
            raise CampaignError(f"runs = {self.runs!r}: a corners campaign flies the 16 vertices of the box "
                                f"(give --runs 16 or omit --runs)")
        if not self.controller:
            object.__setattr__(self, "controller", sc.default_controller)
        if not self.airframe:
            object.__setattr__(self, "airframe", sc.airframes[0])
        if not self.t_end_s:
            object.__setattr__(self, "t_end_s", sc.default_t_end_s)
        if self.controller not in sc.controllers:
            raise CampaignError(
                f"controller {self.controller!r} is not valid for scenario {sc.name!r}; "
                f"valid controllers: {', '.join(sc.controllers)}"
            )
        if self.airframe not in sc.airframes:
            from sitl.airframe import list_airframes

            known = list_airframes()
            what = "is not a known airframe" if self.airframe not in known else \
                f"is not flown by scenario {sc.name!r}"
            raise CampaignError(
                f"airframe {self.airframe!r} {what}; valid airframes for {sc.name}: "
                f"{', '.join(sc.airframes)} (all airframes: {', '.join(known)})"
            )
        u = self.uncertainty
        if isinstance(u, bool) or not isinstance(u, (int, float)) or not (
            math.isfinite(u) and 0.0 <= u <= MAX_UNCERTAINTY
        ):
            raise CampaignError(
                f"uncertainty = {u!r}: must be a relative fraction in [0, {MAX_UNCERTAINTY}] (0.3 = +-30 %)"
            )
        object.__setattr__(self, "uncertainty", float(u))
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise CampaignError(f"runs = {self.runs!r}: must be an integer >= 1")
        if isinstance(self.base_seed, bool) or not isinstance(self.base_seed, int) or self.base_seed < 0:
            raise CampaignError(f"base_seed = {self.base_seed!r}: must be an integer >= 0")
        t = self.t_end_s
        if not (isinstance(t, (int, float)) and math.isfinite(t) and sc.min_t_end_s < t <= sc.max_t_end_s):
            raise CampaignError(
                f"t_end_s = {t!r}: scenario {sc.name!r} allows ({sc.min_t_end_s:g}, {sc.max_t_end_s:g}] s "
                f"(the metric window must fit)"
            )
        object.__setattr__(self, "t_end_s", float(t))

    def seed(self, index: int) -> int:
        return self.base_seed + index

    def identity(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in IDENTITY}

    def replay_command(self, seed: int) -> str:
        """The command that flies the run of ``seed`` again and prints its record."""
        return (
            f"windhover campaign --scenario {self.scenario} --controller {self.controller} "
            f"--airframe {self.airframe} --uncertainty {self.uncertainty!r} --t-end {self.t_end_s!r} "
            f"--seed {self.base_seed}{' --corners' if self.corners else ''} --replay {seed} --json"
        )

    def view_command(self, seed: int, out: str | Path) -> str:
        """The command that flies the run of ``seed`` again into the run directory ``out`` and opens the view."""
        return self.replay_command(seed).replace(" --json", f" --out {out} --view")


# --- the paper-f scenario ----------------------------------------------------------------

def run_record(seed: int, metrics: dict[str, Any], wind_seed: int | None = None) -> dict[str, Any]:
    """The per-run record of a campaign from paper-f style metrics.

    ``success``: the vehicle held (no divergence: |error| <= 50 m, not overturned, no
    integrator blow-up). ``rms_m``: RMS of the 3-D position error over the last 30 s,
    sqrt(rms_x^2 + rms_y^2 + rms_z^2).
    """
    rms = metrics.get("rms_last30_m")
    rec: dict[str, Any] = {
        "seed": seed,
        "wind_seed": wind_seed,
        "success": metrics.get("diverged_at_s") is None and rms is not None and "error" not in metrics,
        "rms_m": math.sqrt(sum(v * v for v in rms.values())) if rms else None,
        "rms_last30_m": rms,
        "max_last30_m": metrics.get("max_last30_m"),
        "diverged_at_s": metrics.get("diverged_at_s"),
        "min_q0": metrics.get("min_q0"),
        "min_TM_N": metrics.get("min_TM_N"),
        "saturated_fraction": metrics.get("saturated_fraction"),
        "limit_violation": metrics.get("limit_violation"),
        "steps": metrics.get("steps"),
        "perturbation": metrics.get("perturbation", {}),
    }
    if "error" in metrics:
        rec["error"] = metrics["error"]
    return rec


def paper_f_chunk(spec: CampaignSpec, seeds: Sequence[int], engine: str = "auto") -> list[dict[str, Any]]:
    """Fly paper-f for each seed (batched for the internal-model cases unless ``engine='scalar'``)."""
    sc = SCENARIOS["paper-f"]
    rels: list[dict[str, float]] | None = None
    if spec.corners:
        from windhover.experiments.paper_f import corner_perturbation

        rels = [corner_perturbation(s - spec.base_seed, spec.uncertainty) for s in seeds]
    if batched(spec, engine):
        if spec.controller not in sc.batched_controllers:
            raise CampaignError(
                f"engine 'batched' flies controllers {', '.join(sc.batched_controllers)}, "
                f"not {spec.controller!r}"
            )
        from windhover.experiments.paper_f_batched import simulate_batch

        metrics = simulate_batch(spec.controller, list(seeds), t_end=spec.t_end_s, perturb=spec.uncertainty,
                                 rels=rels)
        return [run_record(s, m) for s, m in zip(seeds, metrics)]
    from windhover.experiments.paper_f import simulate

    out = []
    for i, s in enumerate(seeds):
        try:
            m = simulate(spec.controller, seed=s, t_end=spec.t_end_s, perturb=spec.uncertainty,
                         record_every=1 << 30, rel=rels[i] if rels is not None else None).metrics
        except (ArithmeticError, ValueError) as exc:  # e.g. a singular torque inversion
            from windhover.experiments.paper_f import perturbation
            from windhover.experiments.paper_f_batched import error_metrics

            rel = rels[i] if rels is not None else \
                perturbation(s, spec.uncertainty) if spec.uncertainty > 0.0 else {}
            m = error_metrics(f"{type(exc).__name__}: {exc}", rel)
        out.append(run_record(s, m))
    return out


# --- the paper-e-gust scenario -----------------------------------------------------------

# Physical Corona parameters perturbed in paper-e-gust campaigns (dotted sitl.dynamics.corona
# names): mass and inertias, rotor aerodynamics and hub, flybar, tail, drive, fuselage drag.
# Nominally-zero and design-limit values (hub_x, twist, limits, supply voltage) stay.
PAPER_E_UNCERTAIN = (
    "body.mass", "body.jxx", "body.jyy", "body.jzz",
    "main_rotor.lift_slope", "main_rotor.blade_inertia", "main_rotor.hub_height",
    "main_rotor.hub_stiffness", "flybar.lock_number", "tail_rotor.lift_slope", "tail_rotor.arm",
    "drive.motor_resistance", "drive.back_emf", "drive.friction",
    "fuselage.area_x", "fuselage.area_y", "fuselage.area_z",
)


def paper_e_gust_chunk(spec: CampaignSpec, seeds: Sequence[int], engine: str = "auto") -> list[dict[str, Any]]:
    """Fly the paper-e gust test on a perturbed Corona in direct mode (windhover/direct.py: the scenario
    ``paper-e-gust`` with a ``[plant]`` table, the autopilot's corona cascade with the case's parameters of
    ``stack_experiments.FF_COMPARE``: ``fb``, ``ff`` (the thesis's feedforward) or ``ff_ext``).

    The seed draws the perturbation (``default_rng(seed)``, one U(-u, u) per parameter of
    :data:`PAPER_E_UNCERTAIN`, in order) and seeds the simulation (sensor noise, wind): the same seed is
    the same plant for every controller, so campaigns of fb, ff and ff_ext pair run by run
    (``python -m windhover.experiments.paper_e --pair-campaigns``).
    Success: the flight ends without a crash; ``rms_m`` is the RMS 3-D deviation from the
    hover point over the test window (3 s to the end).
    """
    from windhover.experiments.paper_e import GUST_WINDOW

    return _paper_e_chunk(spec, seeds, engine, "paper-e-gust", GUST_WINDOW[0], None)


def paper_e_crosswind_chunk(spec: CampaignSpec, seeds: Sequence[int], engine: str = "auto"
                            ) -> list[dict[str, Any]]:
    """The cross-wind fly-through (``paper-e-crosswind``) as :func:`paper_e_gust_chunk`: the seed also
    seeds the pre-flight corridor survey (``stack_experiments._crosswind_setup``); window 2 s to the end."""
    from windhover import stack_experiments as X
    from windhover.experiments.paper_e import CROSS_WINDOW

    return _paper_e_chunk(spec, seeds, engine, "paper-e-crosswind", CROSS_WINDOW[0], X._crosswind_setup)


def paper_e_gust_flight(spec: CampaignSpec, seed: int, run_dir: Path) -> dict[str, Any]:
    """One run of :func:`paper_e_gust_chunk`, its logs in ``run_dir`` (a run directory ``windhover view``
    replays)."""
    from windhover.experiments.paper_e import GUST_WINDOW

    return _paper_e_flight(spec, seed, run_dir, "paper-e-gust", GUST_WINDOW[0], None)


def paper_e_crosswind_flight(spec: CampaignSpec, seed: int, run_dir: Path) -> dict[str, Any]:
    """One run of :func:`paper_e_crosswind_chunk`, its logs in ``run_dir``."""
    from windhover import stack_experiments as X
    from windhover.experiments.paper_e import CROSS_WINDOW

    return _paper_e_flight(spec, seed, run_dir, "paper-e-crosswind", CROSS_WINDOW[0], X._crosswind_setup)


def _paper_e_chunk(spec: CampaignSpec, seeds: Sequence[int], engine: str, scenario_name: str, t0: float,
                   setup: Any) -> list[dict[str, Any]]:
    if engine == "batched":
        raise CampaignError(f"engine 'batched' flies paper-f only; {scenario_name} uses 'scalar' or 'auto'")
    import tempfile

    out = []
    for s in seeds:
        with tempfile.TemporaryDirectory(prefix="windhover-campaign-") as tmp:
            out.append(_paper_e_flight(spec, s, Path(tmp) / "flight", scenario_name, t0, setup))
    return out


def _paper_e_flight(spec: CampaignSpec, seed: int, run_dir: Path, scenario_name: str, t0: float,
                    setup: Any) -> dict[str, Any]:
    """Seed ``seed``'s flight: the perturbed Corona (the plant copy of the scenario in ``run_dir``), the case
    ``spec.controller`` of ``stack_experiments.FF_COMPARE``, the deviation over ``t0`` .. the end."""
    import dataclasses

    import numpy as np

    from sitl.scenario import with_plant
    from windhover import launch as L
    from windhover import stack_experiments as X
    from windhover.direct import DirectError, fly_spec

    case = X.FF_COMPARE["ff"][spec.controller]
    rng = np.random.default_rng(seed)
    rel = {n: float(rng.uniform(-spec.uncertainty, spec.uncertainty)) for n in PAPER_E_UNCERTAIN} \
        if spec.uncertainty > 0.0 else {}
    rec: dict[str, Any] = {"seed": seed, "wind_seed": seed}
    run_dir.mkdir(parents=True, exist_ok=True)
    plant = X.relative_plant(spec.airframe, rel, f"campaign {scenario_name} seed {seed}")
    scenario = str(with_plant(scenario_name, plant, run_dir / "scenario.toml")) if plant else scenario_name
    res = L.resolve_names(scenario, spec.airframe, None, spec.t_end_s)
    shared: dict[str, float] = {}
    ap_args: tuple[str, ...] = ()
    if setup is not None:
        shared, ap_args = setup(run_dir, seed)
    base = L.headless_spec(res, "lockstep", seed, L.Ports(None, 0, 0), run_dir, spec.t_end_s,
                           params={**shared, **case})
    if ap_args:
        base = dataclasses.replace(base, autopilot_args=(*base.autopilot_args, *ap_args))
    try:
        fly_spec(base, quiet=True)
        m = X.deviation_metrics(X.samples(base.run_dir), (t0, spec.t_end_s))
        rec.update(success=True, rms_m=m["rms_dev_m"], peak_m=m["peak_dev_m"],
                   rms_axis_m=m["rms_axis_m"], peak_axis_m=m["peak_axis_m"], diverged_at_s=None)
    except DirectError as exc:  # a crash ends the flight
        rec.update(success=False, rms_m=None, peak_m=None, rms_axis_m=None, peak_axis_m=None,
                   diverged_at_s=None, error=f"{type(exc).__name__}: {exc}")
    rec["perturbation"] = rel
    return rec


def paper_f_flight(spec: CampaignSpec, seed: int, run_dir: Path) -> dict[str, Any]:
    """The run of ``seed`` as a flight in direct mode (windhover/direct.py: the autopilot's controller of the
    case ``spec.controller`` of the paper-f experiment, windhover/stack_experiments.py) on the plant the
    campaign perturbs at that seed (a corner's, with ``corners``), its logs in ``run_dir``. Its record is the
    flight's, on the one control path; the campaign's engines fly the same plant and controller without the
    wires' quantisation."""
    from sitl.scenario import with_plant
    from windhover import launch as L
    from windhover import stack_experiments as X
    from windhover.direct import DirectError, fly_spec
    from windhover.experiments import paper_f as F

    if spec.t_end_s != F.T_END_S:
        raise CampaignError(f"t_end_s = {spec.t_end_s:g}: a paper-f flight is the experiment's {F.T_END_S:g} s "
                            "(its metric window is the last 30 s of it)")
    if spec.corners:
        rel = F.corner_perturbation(seed - spec.base_seed, spec.uncertainty)
    else:
        rel = F.perturbation(seed, spec.uncertainty) if spec.uncertainty > 0.0 else {}
    run_dir.mkdir(parents=True, exist_ok=True)
    plant = X.relative_plant(spec.airframe, rel, f"campaign paper-f seed {seed}")
    scenario = str(with_plant("paper-f", plant, run_dir / "scenario.toml")) if plant else "paper-f"
    res = L.resolve_names(scenario, spec.airframe, None, spec.t_end_s)
    base = L.headless_spec(res, "lockstep", seed, L.Ports(None, 0, 0), run_dir, spec.t_end_s,
                           params=dict(X.PAPER_F_COMPARE["adapt"][spec.controller]))
    try:
        fly_spec(base, quiet=True)
        m = X.paper_f_flight_metrics(run_dir)
    except DirectError as exc:  # a crash ends the flight; its logs are in run_dir up to the crash
        from windhover.experiments.paper_f_batched import error_metrics

        m = error_metrics(f"{type(exc).__name__}: {exc}", rel)
    else:
        # The flight does not stop at the engines' divergence bound; judge it by the same bound (a vehicle
        # flown 200 m away has not held, whatever its last-30 s numbers).
        gone = flight_divergence(run_dir)
        if gone is not None:
            m = {**m, "diverged_at_s": gone, "rms_last30_m": None, "max_last30_m": None}
    return run_record(seed, m)


def flight_divergence(run_dir: Path) -> float | None:
    """The first time of a paper-f flight's truth log at which it left the campaign engines' bound
    (|position error| > paper_f.DIVERGE_POS_M on an axis, or q0 < paper_f.DIVERGE_Q0), else None."""
    import numpy as np

    from sitl.log import load_run
    from windhover.experiments import paper_f as F

    tr = load_run(run_dir / "sitl")["truth"]
    err = np.maximum.reduce([np.abs(tr["pn"]), np.abs(tr["pe"]), np.abs(tr["pd"] + F.HOVER_ALT_M)])
    bad = np.nonzero((err > F.DIVERGE_POS_M) | (tr["q0"] < F.DIVERGE_Q0))[0]
    return float(tr["t_us"][bad[0]]) * 1e-6 if bad.size else None


def _chunk_fn(spec: CampaignSpec) -> Callable[..., list[dict[str, Any]]]:
    fn: Callable[..., list[dict[str, Any]]] = globals()[get_scenario(spec.scenario).chunk]
    return fn


def run_chunk(spec: CampaignSpec, indices: Sequence[int], engine: str = "auto") -> list[dict[str, Any]]:
    """Fly the runs ``indices`` of ``spec``; one record per run, with its ``index``. Picklable task."""
    recs = _chunk_fn(spec)(spec, [spec.seed(i) for i in indices], engine)
    return [{"index": i, **r} for i, r in zip(indices, recs)]


def replay(spec: CampaignSpec, seed: int, engine: str = "scalar", run_dir: Path | None = None) -> dict[str, Any]:
    """Fly the run of ``seed`` again (by default on the scalar engine); with ``run_dir``, as a flight in direct
    mode whose logs go there (the scenario's ``flight``: a run directory that ``windhover view`` replays)."""
    if run_dir is None:
        rec = _chunk_fn(spec)(spec, [seed], engine)[0]
    else:
        rec = globals()[get_scenario(spec.scenario).flight](spec, seed, Path(run_dir))
    return {"index": seed - spec.base_seed, **rec}


# --- campaign directory ------------------------------------------------------------------

def _atomic_write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    os.replace(tmp, path)


def run_path(out_dir: str | Path, index: int) -> Path:
    return Path(out_dir) / RUNS_DIR / f"{index:06d}.json"


def prepare_dir(out_dir: str | Path, spec: CampaignSpec) -> Path:
    """Create or reopen a campaign directory for ``spec``; refuse one made for another campaign."""
    d = Path(out_dir)
    man = d / MANIFEST_FILE
    if man.exists():
        try:
            old = json.loads(man.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise CampaignDirError(f"{man}: unreadable campaign manifest ({exc})") from None
        if old.get("kind") != KIND:
            raise CampaignDirError(f"{man}: not a windhover campaign manifest (kind {old.get('kind')!r})")
        diff = [k for k in IDENTITY if old.get(k, IDENTITY_DEFAULTS.get(k)) != getattr(spec, k)]
        if diff:
            theirs = ", ".join(f"{k} {old.get(k)!r}" for k in diff)
            ours = ", ".join(f"{k} {getattr(spec, k)!r}" for k in diff)
            raise CampaignDirError(
                f"{d}: this campaign directory was made for {theirs}; this campaign has {ours}. "
                f"Refusing to mix results: choose another --out directory"
            )
        runs = max(int(old.get("runs", 0)), spec.runs)
    else:
        if d.exists() and any(d.iterdir()):
            raise CampaignDirError(
                f"{d}: directory exists, is not empty and has no {MANIFEST_FILE}: not a campaign "
                f"directory; choose another --out directory"
            )
        runs = spec.runs
    from windhover import __version__

    (d / RUNS_DIR).mkdir(parents=True, exist_ok=True)
    # A killed campaign may leave a half-written tmp file; the run it held is flown again.
    for stale in (d / RUNS_DIR).glob(".*.tmp"):
        stale.unlink(missing_ok=True)
    manifest = {
        "format": FORMAT, "kind": KIND, **spec.identity(), "runs": runs,
        "random_wind": get_scenario(spec.scenario).random_wind,
        "seed_rule": "seed = base_seed + run index",
        "version": __version__,
    }
    if not man.exists():
        manifest["created"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    else:
        manifest["created"] = json.loads(man.read_text()).get("created")
    _atomic_write_json(man, manifest)
    return d


def load_runs(out_dir: str | Path, spec: CampaignSpec, runs: int | None = None) -> dict[int, dict[str, Any]]:
    """The valid run records on disk for indices < runs (an unreadable file counts as missing)."""
    n = spec.runs if runs is None else runs
    out: dict[int, dict[str, Any]] = {}
    for i in range(n):
        p = run_path(out_dir, i)
        if not p.exists():
            continue
        try:
            rec = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if rec.get("index") == i and rec.get("seed") == spec.seed(i):
            out[i] = rec
    return out


def save_run(out_dir: str | Path, record: dict[str, Any]) -> Path:
    p = run_path(out_dir, int(record["index"]))
    _atomic_write_json(p, record)
    return p


# --- summary statistics --------------------------------------------------------------------

def percentile(sorted_values: Sequence[float], p: float) -> float:
    """Linear-interpolation percentile of sorted data (position (n - 1) p / 100)."""
    n = len(sorted_values)
    if n == 0:
        raise ValueError("percentile of no values")
    pos = (n - 1) * p / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, n - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)


def worst_run(records: Iterable[dict[str, Any]]) -> dict[str, Any] | None:
    """An errored run, else the earliest divergence, else the largest RMS error (ties: lowest index)."""
    recs = list(records)
    if not recs:
        return None

    def key(r: dict[str, Any]) -> tuple[int, float, int]:
        if "error" in r:
            return (0, 0.0, r["index"])
        if not r["success"]:
            return (1, r["diverged_at_s"] if r["diverged_at_s"] is not None else 0.0, r["index"])
        return (2, -r["rms_m"], r["index"])

    return min(recs, key=key)


def summarize(spec: CampaignSpec, records: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Success rate, distribution of the RMS position error and the worst case with its seed."""
    recs = [records[i] for i in sorted(records)]
    ok = [r for r in recs if r["success"]]
    rms = sorted(r["rms_m"] for r in ok)
    dist: dict[str, Any] | None = None
    if rms:
        dist = {"mean": sum(rms) / len(rms), "min": rms[0], "max": rms[-1]}
        dist.update({f"p{p}": percentile(rms, p) for p in PERCENTILES})
    w = worst_run(recs)
    worst = None
    if w is not None:
        worst = {
            "index": w["index"], "seed": w["seed"], "success": w["success"], "rms_m": w["rms_m"],
            "diverged_at_s": w["diverged_at_s"], "error": w.get("error"),
            "replay": spec.replay_command(w["seed"]),
        }
    return {
        **spec.identity(),
        "runs": spec.runs,
        "completed": len(recs),
        "successes": len(ok),
        "failures": len(recs) - len(ok),
        "success_rate": len(ok) / len(recs) if recs else 0.0,
        "rms_m": dist,
        "rms_window": get_scenario(spec.scenario).rms_window,
        "worst": worst,
        "failed_seeds": [r["seed"] for r in recs if not r["success"]],
    }


# --- execution -----------------------------------------------------------------------------

class Progress:
    """A progress bar on stderr (no dependency); a line per update when stderr is not a tty."""

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None, enabled: bool = True,
                 label: str = "campaign") -> None:
        self.total, self.done, self.label = total, done, label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.start_done = done
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -1.0
        self.update(0)

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter()
        if not self.tty and self.done < self.total and now - self._last < 1.0 and n:
            return
        self._last = now
        el = now - self.t0
        frac = self.done / self.total if self.total else 1.0
        width = 30
        bar = "#" * int(round(width * frac)) + "." * (width - int(round(width * frac)))
        new = self.done - self.start_done
        eta = el / new * (self.total - self.done) if new else float("nan")
        eta_s = f"{eta:.0f} s" if math.isfinite(eta) else "?"
        line = f"{self.label} [{bar}] {self.done}/{self.total} runs  {el:.0f} s elapsed, ETA {eta_s}"
        self.stream.write(("\r" + line) if self.tty else (line + "\n"))
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def parse_scheduler(address: str) -> str:
    """``dask://HOST:PORT`` (or ``tcp://HOST:PORT``) -> the distributed address ``tcp://HOST:PORT``."""
    for prefix in ("dask://", "tcp://"):
        if address.startswith(prefix):
            rest = address[len(prefix):]
            host, sep, port = rest.rpartition(":")
            if sep and host and port.isdigit() and 0 < int(port) < 65536:
                return f"tcp://{host}:{port}"
    raise CampaignError(f"scheduler {address!r}: expected dask://HOST:PORT, e.g. dask://127.0.0.1:8786")


def chunks(indices: Sequence[int], workers: int, batch: int | None, max_batch: int = 256) -> list[list[int]]:
    """Split pending run indices into tasks of ``batch`` runs (default: spread evenly over the
    workers, at most ``max_batch`` per task)."""
    n = len(indices)
    if n == 0:
        return []
    size = batch if batch else max(1, min(max_batch, math.ceil(n / max(1, workers))))
    return [list(indices[k:k + size]) for k in range(0, n, size)]


def batched(spec: CampaignSpec, engine: str) -> bool:
    """Whether the chunks of ``spec`` are flown as vectorised batches."""
    return engine == "batched" or (
        engine == "auto" and spec.controller in get_scenario(spec.scenario).batched_controllers
    )


def run_campaign(
    spec: CampaignSpec,
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    batch: int | None = None,
    engine: str = "auto",
    progress: bool = True,
    stream: TextIO | None = None,
) -> dict[str, Any]:
    """Fly the runs of ``spec`` not yet in ``out_dir``, save each, and return the summary.

    ``workers``: local processes (default ``os.cpu_count()``; 1 flies in this process).
    ``scheduler``: ``dask://HOST:PORT`` to run the tasks on a Dask distributed cluster instead.
    """
    if engine not in ENGINES:
        raise CampaignError(f"engine {engine!r}: allowed {', '.join(ENGINES)}")
    w = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(w, bool) or not isinstance(w, int) or w < 1:
        raise CampaignError(f"workers = {workers!r}: must be an integer >= 1")
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch < 1):
        raise CampaignError(f"batch = {batch!r}: must be an integer >= 1 (runs per task)")
    address = parse_scheduler(scheduler) if scheduler else None
    d = prepare_dir(out_dir, spec)
    done = load_runs(d, spec)
    pending = [i for i in range(spec.runs) if i not in done]
    bar = Progress(spec.runs, len(done), stream, progress, f"campaign {spec.scenario}/{spec.controller}")
    t0 = time.perf_counter()
    flown_s = 0.0
    max_batch = 256 if batched(spec, engine) else 1   # scalar: one run per task, finest resume
    client = _dask_client(address) if address is not None and pending else None
    try:
        if client is not None:
            slots = max(1, sum(client.nthreads().values()))
            results = _execute_dask(client, spec, chunks(pending, slots, batch, max_batch), engine)
        else:
            results = _execute(spec, chunks(pending, w, batch, max_batch), w, engine)
        for recs in results:
            for r in recs:
                save_run(d, r)
                done[r["index"]] = r
                flown_s += r["diverged_at_s"] if r.get("diverged_at_s") is not None else spec.t_end_s
            bar.update(len(recs))
    finally:
        bar.close()
        if client is not None:
            client.close()
    wall = time.perf_counter() - t0
    summary = summarize(spec, load_runs(d, spec))
    summary["out_dir"] = str(d)
    if summary["worst"] is not None:
        # The worst run as a flight to watch: its run directory inside the campaign's.
        seed = summary["worst"]["seed"]
        summary["worst"]["view"] = spec.view_command(seed, d / f"worst-seed-{seed}")
    summary["flown_now"] = len(pending)
    summary["wall_s"] = wall
    # Simulated seconds actually flown (a diverged run stops at its divergence) per wall second.
    summary["vehicle_s_per_s"] = flown_s / wall if pending and wall > 0 else None
    _atomic_write_json(d / SUMMARY_FILE, summary)
    return summary


def _execute(
    spec: CampaignSpec, tasks: list[list[int]], workers: int, engine: str
) -> Iterable[list[dict[str, Any]]]:
    """Yield the records of each task as it completes (local process pool)."""
    if workers == 1 or len(tasks) <= 1:
        for t in tasks:
            yield run_chunk(spec, t, engine)
        return
    import concurrent.futures as cf

    with cf.ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
        futs = [pool.submit(run_chunk, spec, t, engine) for t in tasks]
        try:
            for f in cf.as_completed(futs):
                yield f.result()
        except BaseException:
            for f in futs:
                f.cancel()
            raise


def _dask_client(address: str) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise CampaignError("--scheduler needs Dask distributed: pip install 'windhover[dask]'") from None
    try:
        return Client(address, timeout="20s")
    except OSError as exc:
        raise CampaignError(f"scheduler {address}: cannot connect ({exc})") from None


def _execute_dask(
    client: Any, spec: CampaignSpec, tasks: list[list[int]], engine: str
) -> Iterable[list[dict[str, Any]]]:
    """Yield the records of each task as the cluster completes it."""
    from distributed import as_completed

    futs = [client.submit(run_chunk, spec, t, engine, pure=False) for t in tasks]
    for f in as_completed(futs):
        yield f.result()
