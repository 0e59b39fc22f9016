"""The flown thesis experiments, declared once: scenario, cases, plant overrides, metrics and figures.

An experiment (:class:`StackExperiment`, registered in :data:`EXPERIMENTS` by scenario name) is its
scenario (sitl/scenarios/NAME.toml), its comparisons (``--compare NAME`` -> case -> autopilot parameters,
plus per-case ``[plant]`` overrides) and a metrics function over the flights' logs. :func:`run` flies every
case with the flight function it is given, each into its own run directory, and reports:

- ``windhover launch --headless --clock lockstep --scenario S --compare C`` flies them as processes
  (``windhover sitl`` + ``windhover autopilot``, windhover/launch.py ``fly_headless``);
- ``windhover experiment run S`` flies them in direct mode (windhover/direct.py ``fly_spec``: the same
  code in one process), with the same logs byte for byte, so the same metrics to the last bit.

The metrics read the simulator's run log (``truth`` group, :func:`sitl.log.load_run`: the true state at
the control ticks t_k = k * 20 ms, the state at the tick's start time) and the autopilot's tick log
(``ticks.csv``: the reference it tracked at each t_k). paper-e: the deviation of the true position from
the reference over the experiment's window (:func:`deviation_metrics`); paper-a: Tables 5.1-5.3
(:func:`paper_a_report`); paper-f: the last 30 s of each case (:func:`paper_f_report`), on the plant
``paper_f.perturbation(seed)`` names (``--compare adapt``, every uncertain parameter times
1 + U(-0.3, 0.3) in the scenario's ``[plant]`` table, the autopilot keeping the airframe file's nominal
values) or the unperturbed one (``nominal``); case ``measured`` (Fig. 10.3) flies the internal model with
the disturbance measured (IM_MEASURED 1) on the scenario's force instrument, unperturbed in both.
How a report was flown (mode, wall time per case, the processes' counters) is its ``metadata``.

A scenario without a registered experiment is flown as one case and reported with paper-e's measures,
the window being the ticks in which the autopilot holds or flies a set-point (HOLD, GOTO, FLYTHROUGH).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from windhover.experiments.result import ExperimentResult
from windlink import tick_log
from windlink.tick_log import TickRow

TICK_US = 20_000
FLYING_MODES = ("HOLD", "GOTO", "FLYTHROUGH")
CTL_FF_CASE = {0.0: "fb", 1.0: "ff", 2.0: "ff"}


class StackExperimentError(RuntimeError):
    """No such comparison for the scenario, or the logs of a flight are incomplete."""


# What an experiment prepares before its cases fly: (run directory, seed) -> autopilot parameters
# and extra autopilot argv shared by every case (e.g. the cross-wind test's surveyed wind map).
Setup = Callable[[Path, int], tuple[dict[str, float], tuple[str, ...]]]
# The report of an experiment from its flights (case -> flight directory): metrics and table.
Evaluate = Callable[[dict[str, Path]], tuple[dict[str, Any], list[list[Any]]]]
# The simulated plant of one case: (compare, case, seed, airframe) -> the scenario's [plant] entries,
# dotted parameter name -> (value, unit, source); empty: the airframe file (sitl/scenario.py).
PlantFor = Callable[[str | None, str, int, str], dict[str, tuple[float, str, str]]]


# The figures of an experiment from its flights (case -> flight directory) into a directory.
Figures = Callable[[str, dict[str, Path], Path], list[Path]]


@dataclass(frozen=True)
class CampaignDef:
    """How an experiment flies as a Monte-Carlo campaign (windhover/campaign.py, docs/campaigns.md).

    ``controllers``: the cases of one of the experiment's comparisons (the first listed is not the default:
    ``default_controller`` is). ``chunk``: the name of a function of windhover/campaign.py,
    ``(spec, seeds, engine) -> list[dict]``, one run record per seed (``campaign.run_record``); ``flight``:
    one of ``(spec, seed, run_dir) -> record``, the seed's flight in direct mode with its logs in ``run_dir``
    (``--replay SEED --out DIR``).
    ``random_wind``: the run seed also draws the wind."""

    name: str
    description: str
    airframes: tuple[str, ...]
    controllers: tuple[str, ...]
    default_controller: str
    default_t_end_s: float
    min_t_end_s: float
    random_wind: bool
    chunk: str
    flight: str
    batched_controllers: tuple[str, ...] = ()
    max_t_end_s: float = 3600.0
    rms_window: str = "last 30 s"


@dataclass(frozen=True)
class StackExperiment:
    """An experiment: its scenario's cases, what they fly, and the metrics of their flights.

    Flown through the processes (``windhover launch --headless --compare C``) or in direct mode
    (``windhover experiment run NAME``, windhover/direct.py): the same cases, the same logs, the same
    metrics."""

    name: str                                       # the report's experiment name (= the scenario's)
    window: tuple[float, float]                     # metric window, s
    compare: dict[str, dict[str, dict[str, float]]]  # --compare NAME -> case -> autopilot parameters
    setup: Setup | None = None
    evaluate: Evaluate | None = None                # metrics + table from the flights (default: paper E's)
    plant: PlantFor | None = None                   # per-case plant parameters (default: the airframe's)
    default_compare: str | None = None              # the comparison ``experiment run`` flies
    figures: Figures | None = None                  # figures of the flights (default: deviation_figures)
    campaign: CampaignDef | None = None             # its Monte-Carlo campaign (CAMPAIGNS), if it has one


# paper-e: feedback only (``fb``); the thesis's inversion feedforward exactly as printed (``ff``: the rotor-only
# model of 9.26-9.38, one pass, FF_FUSELAGE 0, FF_PASSES 1); and with the project's two additions (``ff_ext``:
# the fuselage drag term with the position loop's a_ff = -dF/m, FF_FUSELAGE 1, and four fixed-point passes of
# (9.28)-(9.36), FF_PASSES 4). docs/experiments.md "paper-e".
FF_THESIS = {"CTL_FF": 2.0, "FF_FUSELAGE": 0.0, "FF_PASSES": 1.0}
FF_EXTENDED = {"CTL_FF": 2.0, "FF_FUSELAGE": 1.0, "FF_PASSES": 4.0}
# ``--compare ablation``: each addition on its own (four passes alone, the fuselage term alone).
FF_COMPARE = {"ff": {"fb": {"CTL_FF": 0.0}, "ff": FF_THESIS, "ff_ext": FF_EXTENDED},
              "ablation": {"ff": FF_THESIS, "ff_passes": {**FF_THESIS, "FF_PASSES": 4.0},
                           "ff_fuselage": {**FF_THESIS, "FF_FUSELAGE": 1.0}, "ff_ext": FF_EXTENDED}}


def _paper_e_gust() -> StackExperiment:
    from windhover.experiments.paper_e import GUST_WINDOW

    return StackExperiment("paper-e-gust", GUST_WINDOW, FF_COMPARE, default_compare="ff",
                           campaign=CAMPAIGNS["paper-e-gust"])


# --------------------------------------------------------------------------- paper-e-crosswind

WIND_MAP_FILE = "wind-map.json"


def crosswind_flythrough() -> tuple[dict[str, float], float]:
    """The cross-wind path as the autopilot's FLYTHROUGH: ``FT_*`` parameters and its start time.

    The line of paper_e's layout, y0 -> y1 east at CROSS_SPEED from CROSS_T_START; the mode machine's
    profile has no speed ramps."""
    from windhover.experiments import paper_e as P

    return ({"FT_HEADING": 90.0, "FT_LENGTH": P.CROSS_Y1 - P.CROSS_Y0, "FT_SPEED": P.CROSS_SPEED},
            P.CROSS_T_START)


def flythrough_reference(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                            tuple[float, float, float]]:
    """Position, velocity, acceleration of the stack's cross-wind reference at ``t`` (s): the
    FLYTHROUGH of autopilot/modes.py started at CROSS_T_START from the hold point, constant speed,
    then HOLD at the east end (what tests/integration/test_stack_experiments.py checks the logged
    reference against)."""
    from windhover.experiments import paper_e as P

    ft, t0 = crosswind_flythrough()
    hx, _, hz = P.HOVER_NED
    if t < t0:
        return (hx, P.CROSS_Y0, hz), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    length, v = ft["FT_LENGTH"], ft["FT_SPEED"]
    s = min(length, v * (t - t0))
    return (hx, P.CROSS_Y0 + s, hz), (0.0, v if s < length else 0.0, 0.0), (0.0, 0.0, 0.0)


def _crosswind_setup(run_dir: Path, seed: int) -> tuple[dict[str, float], tuple[str, ...]]:
    """Survey the corridor as direct mode does (``paper_e.survey_corridor(seed)``), write the map
    for the autopilot, and script the fly-through."""
    from autopilot.estimation.wind_map_file import write_wind_map
    from windhover.experiments.paper_e import survey_corridor

    wmap = survey_corridor(seed)[0]
    path = write_wind_map(wmap, run_dir / WIND_MAP_FILE,
                          f"windhover.experiments.paper_e.survey_corridor(seed={seed})")
    params, t0 = crosswind_flythrough()
    return params, ("--wind-map", str(path.resolve()), "--flythrough-at", repr(t0))


def crosswind_figures(name: str, dirs: dict[str, Path], out_dir: Path) -> list[Path]:
    """Fig. 9.6 (the deviation of every case, :func:`deviation_figures`) and Fig. 9.7: the 3-D path of the
    cross-wind flight, the true position of every case at the control ticks of the same flights, with the
    reference line and the fan (2.5 m north of the path, blowing south)."""
    from windhover.experiments import paper_e as P
    from windhover.experiments.report import _pyplot, _save_figure

    figs = deviation_figures(name, dirs, out_dir)
    plt = _pyplot()
    fig = plt.figure(figsize=(8.0, 6.0))
    ax = fig.add_subplot(projection="3d")
    styles = ("-", "--", ":", "-.")
    for j, (case, d) in enumerate(dirs.items()):
        s = samples(d)
        # Plotted east-north-up (the thesis's view): x east, y north, z height.
        ax.plot([p[1] for p in s.pos], [p[0] for p in s.pos], [-p[2] for p in s.pos], styles[j % 4], label=case)
    hx, _, hz = P.HOVER_NED
    ax.plot([P.CROSS_Y0, P.CROSS_Y1], [hx, hx], [-hz, -hz], "k-", linewidth=0.8, label="reference")
    ax.scatter([0.0], [P.CROSS_FAN_NORTH], [-hz], marker="s", color="k", label="fan (blows south)")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("up (m)")
    ax.set_title(f"{name}: 3-D path of each case (cf. Fig. 9.7)")
    ax.legend(loc="upper left", fontsize=8)
    figs.append(_save_figure(plt, fig, out_dir / f"{name}-path3d.png"))
    return figs


def _paper_e_crosswind() -> StackExperiment:
    from windhover.experiments.paper_e import CROSS_WINDOW

    return StackExperiment("paper-e-crosswind", CROSS_WINDOW, FF_COMPARE, _crosswind_setup, default_compare="ff",
                           campaign=CAMPAIGNS["paper-e-crosswind"],
                           figures=crosswind_figures)


# --------------------------------------------------------------------------- paper-a

PAPER_A_COMPARE = {"ff": {"fb": {"CTL_FF": 0.0}, "ff": {"CTL_FF": 1.0}}}


def paper_a_window(wind_file: Path | None = None) -> tuple[int, int, float, float]:
    """The direct run's metric window: index range [i0, i1) of the 200 Hz samples k * 5 ms (the
    30 s of the largest mean |x wind| of the interpolated record ``wind_file``, default the shipped
    one, ``paper_a.strongest_window``), its mean wind speed and the record's."""
    from sitl.wind.replay import ReplayWind, read_wind_csv
    from windhover import design as dsg
    from windhover.experiments import paper_a as A

    wind_file = dsg.WIND_CSV if wind_file is None else wind_file
    times, vels = read_wind_csv(wind_file)
    wind = ReplayWind(times, vels, time_offset=times[0], source=str(wind_file))
    rate = 200.0
    n = int(round(A.T_END_S * rate))
    t = [k / rate for k in range(n + 1)]
    speed = [abs(wind.velocity(tk, (0.0, 0.0, 0.0))[0]) for tk in t]
    i0, i1 = A.strongest_window(t, speed, A.WINDOW_S)
    return i0, i1, sum(speed[i0:i1]) / (i1 - i0), sum(speed) / len(speed)


def paper_a_series(flight_dir: Path, i0: int, i1: int) -> dict[str, list[float]]:
    """x, y, z (position error from the hover point, NED) and v_x, v_y, v_z (body velocity R^T v,
    FRD) of the simulator's truth at the 200 Hz samples k = i0 .. i1 - 1, as ``paper_a.Run``."""
    import numpy as np

    from sitl.log import load_run
    from windhover.experiments import paper_a as A
    from windlink.frames import ned_to_body

    tr = load_run(flight_dir / "sitl")["truth"]
    t_us = tr["t_us"].astype(np.int64)
    step_us = 5_000
    want = np.arange(i0, i1, dtype=np.int64) * step_us
    idx = np.searchsorted(t_us, want)
    if idx[-1] >= len(t_us) or not np.array_equal(t_us[idx], want):
        raise StackExperimentError(f"{flight_dir}: the run log does not cover the metric window "
                                   f"{want[0] * 1e-6:g}-{want[-1] * 1e-6:g} s (fly the full {A.T_END_S:g} s)")
    out: dict[str, list[float]] = {s: [] for s in A.STATES}
    ref = (0.0, 0.0, -A.HOVER_ALT_M)
    for i in idx:
        q = (float(tr["q0"][i]), float(tr["q1"][i]), float(tr["q2"][i]), float(tr["q3"][i]))
        vb = ned_to_body(q, (float(tr["vn"][i]), float(tr["ve"][i]), float(tr["vd"][i])))
        for k, name in enumerate(("pn", "pe", "pd")):
            out[A.STATES[k]].append(float(tr[name][i]) - ref[k])
        for k in range(3):
            out[A.STATES[3 + k]].append(vb[k])
    return out


def paper_a_improvement(fb: dict[str, list[float]], ff: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    """Table 5.2 (``imp_pct``, Imp of eq. 5.7) and Table 5.3's change of peak-to-peak (``p2p_change_pct``)
    of the feedforward run ``ff`` against the feedback-only run ``fb`` (series of :func:`paper_a_series`)."""
    from windhover.experiments import paper_a as A

    p_fb = {s: A.peak_to_peak(fb[s]) for s in A.STATES}
    p_ff = {s: A.peak_to_peak(ff[s]) for s in A.STATES}
    return {"imp_pct": {s: A.imp_pct(fb[s], ff[s]) for s in A.STATES},
            "p2p_change_pct": {s: 100.0 * (p_fb[s] - p_ff[s]) / p_fb[s] for s in A.STATES}}


def paper_a_report(dirs: dict[str, Path]) -> tuple[dict[str, Any], list[list[Any]]]:
    """Tables 5.2-5.3 (Imp (5.7), peak-to-peak and its change) by paper_a's own functions, over the
    direct run's window; the surrogate's Table 5.1 is a design-time number, not a flight's."""
    from autopilot.control.surrogate import Surrogate
    from sitl.airframe import load_airframe
    from windhover import design as dsg
    from windhover.experiments import paper_a as A

    i0, i1, mean_wind, record_wind = paper_a_window()
    ser = {c: paper_a_series(d, i0, i1) for c, d in dirs.items()}
    # Table 5.1 is the design's (the surrogate against fresh trims of the record's winds), not a flight's.
    err, n_test = A.surrogate_test_error(load_airframe(dsg.AIRFRAME), Surrogate.load(dsg.SURROGATE_FILE),
                                         dsg.WIND_CSV)
    metrics: dict[str, Any] = {
        "rms": {c: {s: A._rms(v[s]) for s in A.STATES} for c, v in ser.items()},
        "p2p": {c: {s: A.peak_to_peak(v[s]) for s in A.STATES} for c, v in ser.items()},
        "window_s": [i0 * 0.005, (i1 - 1) * 0.005], "window_mean_wind_m_s": mean_wind,
        "record_mean_wind_m_s": record_wind, "surrogate_err_pct": err, "surrogate_test_points": n_test,
        "lqr_closed_loop_radius": A.load_gains().closed_loop_radius,
    }
    table: list[list[Any]] = [["state", *[f"p2p {c}" for c in ser], *[f"rms {c}" for c in ser]]]
    if "fb" in ser and "ff" in ser:
        fb, ff = ser["fb"], ser["ff"]
        metrics.update(paper_a_improvement(fb, ff))
        metrics["p2p_fb"], metrics["p2p_ff"] = metrics["p2p"]["fb"], metrics["p2p"]["ff"]
        metrics["rms_fb"], metrics["rms_ff"] = metrics["rms"]["fb"], metrics["rms"]["ff"]
        metrics["thesis"] = A.THESIS
        checks = {"imp_x_positive": metrics["imp_pct"]["x"] > 0.0, "imp_z_positive": metrics["imp_pct"]["z"] > 0.0,
                  "p2p_x_reduced": metrics["p2p_ff"]["x"] < metrics["p2p_fb"]["x"],
                  "p2p_z_reduced": metrics["p2p_ff"]["z"] < metrics["p2p_fb"]["z"],
                  "surrogate_err_within_thesis": all(err[c] <= A.THESIS["surrogate_err_pct"][c] for c in A.CONTROLS)}
        metrics["checks"], metrics["pass"] = checks, all(checks.values())
        table[0] += ["Imp %", "thesis Imp %"]
    for s in A.STATES:
        row: list[Any] = [s, *[metrics["p2p"][c][s] for c in ser], *[metrics["rms"][c][s] for c in ser]]
        if "imp_pct" in metrics:
            row += [metrics["imp_pct"][s], A.THESIS["imp_pct"][s]]
        table.append(row)
    table.append(["Table 5.1", "err %", "thesis err %", *[""] * (len(table[0]) - 3)])
    for c in A.CONTROLS:
        table.append([c, err[c], A.THESIS["surrogate_err_pct"][c], *[""] * (len(table[0]) - 3)])
    return metrics, table


def paper_a_figures(name: str, dirs: dict[str, Path], out_dir: Path) -> list[Path]:
    """Figs 5.10-5.21: each state over the strongest-wind window, feedback and feedforward, with the
    single-sided amplitude spectra."""
    from windhover.experiments import paper_a as A
    from windhover.experiments.report import Panel, Trace, spectrum_figure, time_series_figure

    if not {"fb", "ff"} <= set(dirs):
        return deviation_figures(name, dirs, out_dir)
    i0, i1, _, _ = paper_a_window()
    fb, ff = paper_a_series(dirs["fb"], i0, i1), paper_a_series(dirs["ff"], i0, i1)
    t = [k * 0.005 for k in range(i0, i1)]
    labels = {"x": ("Position in x-axis, x", "m"), "y": ("Position in y-axis, y", "m"),
              "z": ("Position in z-axis, z (down)", "m"), "vx": ("Body velocity v_x", "m/s"),
              "vy": ("Body velocity v_y", "m/s"), "vz": ("Body velocity v_z", "m/s")}
    figs = []
    for j, s in enumerate(A.STATES):
        title, unit = labels[s]
        num = 10 + 2 * j
        figs.append(time_series_figure(out_dir / f"fig5_{num:02d}_{s}.png", t, [
            Panel(f"{s} ({unit})", [Trace("feedback", fb[s], "--"), Trace("feedback + feedforward", ff[s])]),
        ], title=f"Fig. 5.{num}: {title}, strongest-wind window. Imp = {A.imp_pct(fb[s], ff[s]):.0f} %"))
        figs.append(spectrum_figure(out_dir / f"fig5_{num + 1:02d}_{s}_spectrum.png",
                                    [("feedback", fb[s]), ("feedback + feedforward", ff[s])], 0.005,
                                    ylabel=f"|{s}(f)| ({unit})", fmax=2.0,
                                    title=f"Fig. 5.{num + 1}: single-sided amplitude spectrum of {s}"))
    return figs


def _paper_a() -> StackExperiment:
    i0, i1, _, _ = paper_a_window()
    return StackExperiment("paper-a", (i0 * 0.005, (i1 - 1) * 0.005), PAPER_A_COMPARE, evaluate=paper_a_report,
                           default_compare="ff", figures=paper_a_figures)


# --------------------------------------------------------------------------- paper-f

# The internal model (CTL_FB 2) with adaptation off (IM_GAIN 0: gamma = 0, Psi_hat_2 from zero) and on
# (IM_GAIN 5, paper_f.ADAPT_GAINS.gamma), and the cascade PID (CTL_FB 1) with paper_f.PID_GAINS (the
# designed baseline, windhover/experiments/paper_f_pid_design.py; tests/control/test_paper_f_pid.py checks
# these parameters are those gains); case ``measured`` (Fig. 10.3) the internal model with the disturbance
# measured (IM_MEASURED 1) on the scenario's force instrument, never perturbed (paper_f_plant).
# The internal model's attitude loop at its direct-mode design (IM_ATT_SCALE 1: ImGains' K_P, K_D), not the
# autopilot's default, which is lowered for the lab Vicon's delay: the paper-f scenario's Vicon has none (the
# thesis's exact measurement). The PID's attitude loop (9.5 rad/s) is designed for the lab's latency.
# ``adapt`` flies them on direct mode's perturbed plant (paper_f_plant), ``nominal`` on the airframe file's.
_PAPER_F_CASES = {"measured": {"CTL_FB": 2.0, "IM_MEASURED": 1.0, "IM_ATT_SCALE": 1.0},
                  "adapt_off": {"CTL_FB": 2.0, "IM_GAIN": 0.0, "IM_ATT_SCALE": 1.0},
                  "adapt_on": {"CTL_FB": 2.0, "IM_GAIN": 5.0, "IM_ATT_SCALE": 1.0},
                  "pid": {"CTL_FB": 1.0, "PID_XY_KP": 9.1875, "PID_XY_KD": 5.25, "PID_XY_KI": 5.359375,
                          "PID_Z_KP": 9.1875, "PID_Z_KD": 5.25, "PID_Z_KI": 5.359375, "PID_I_MAX": 8.0,
                          "PID_TILT_MAX": 0.8, "ATT_WN_RP": 9.5, "ATT_WN_Y": 9.5, "ATT_ZETA": 0.8}}
PAPER_F_COMPARE = {"adapt": _PAPER_F_CASES, "nominal": _PAPER_F_CASES}


def paper_f_plant(compare: str | None, case: str, seed: int, airframe: str) -> dict[str, tuple[float, str, str]]:
    """The ``[plant]`` of one paper-f case: the plant ``paper_f.simulate(case, seed)`` flies.

    Direct mode perturbs at every seed, the default 0 included ("parameter uncertainties up to
    30 %" is the experiment of Figs 10.4-10.5, not an option): every parameter of
    ``paper_f.UNCERTAIN`` is the airframe's value times 1 + ``paper_f.perturbation(seed)[name]``,
    computed as ``paper_f.perturbed_model`` does (the same float; zero values, which it leaves zero,
    are not listed), except in case ``measured``
    (Fig. 10.3, unperturbed in both comparisons, as direct mode flies it). So ``--compare adapt`` flies the perturbed
    plant at every seed, and ``--compare nominal`` (or a launch without ``--compare``) the airframe
    file's, the comparison with ``simulate(case, perturb=0.0)``."""
    from windhover.experiments import paper_f as F

    if compare != "adapt" or case == "measured":
        return {}
    return relative_plant(airframe, F.perturbation(seed, F.PERTURBATION), f"paper_f.perturbation(seed={seed})")


def relative_plant(airframe: str, rel: dict[str, float], why: str) -> dict[str, tuple[float, str, str]]:
    """A scenario's ``[plant]`` entries for the airframe's parameters times 1 + ``rel[name]`` (dotted names),
    each with its unit and the source ``why``; parameters that are zero stay zero and are not listed."""
    import dataclasses as dc

    from sitl.airframe import load_airframe

    params = load_airframe(airframe).params
    out = {}
    for name, r in rel.items():
        group, key = name.split(".")
        g = getattr(params, group)
        if getattr(g, key) == 0.0:
            continue  # a relative perturbation leaves a zero (simple's y_M: 0 x (1 + r) = 0) zero: nothing to fly
        unit = {f.name: f for f in dc.fields(g)}[key].metadata["unit"]
        out[name] = (getattr(g, key) * (1.0 + r), unit, f"{why}: {100.0 * r:+.3f} % of the airframe's")
    return out


def flown_perturbation(flight_dir: Path) -> dict[str, float]:
    """The relative perturbation the simulator flew (value / nominal - 1 per parameter), from the run
    log's meta ``plant`` (sitl/node.py); empty for the airframe file's plant."""
    from sitl.log import load_run

    plant = load_run(flight_dir / "sitl").meta.get("plant", {})
    return {name: e["value"] / e["nominal"] - 1.0 for name, e in plant.items()
            if isinstance(e["nominal"], (int, float)) and e["nominal"]}


def paper_f_flight_metrics(flight_dir: Path) -> dict[str, Any]:
    """paper_f.simulate's metrics of one flight from the simulator's truth log: RMS and max |error|
    per axis from the hover point over the last WINDOW_S s (t >= T_END_S - WINDOW_S, every physics
    step, as direct mode), min q0, min T_M (from the second tick: the first is the ground command sent
    before the first pose); ``saturated_fraction`` the fraction of physics steps (after the first tick)
    with an applied control at one of the airframe's limits (``paper_f.saturated_fraction_of``: the
    plant's view, it enforces them, sitl/dynamics/simple.py); ``diverged_at_s`` None (a crash ends the stack run with
    an error instead); ``perturbation`` the one flown (:func:`flown_perturbation`), as direct mode's
    ``paper_f.perturbation(seed)`` up to rounding (1e-15), without the parameters that are zero in
    the airframe (unchanged by a relative perturbation)."""
    import numpy as np

    from sitl.log import load_run
    from windhover.experiments import paper_f as F

    tr = load_run(flight_dir / "sitl")["truth"]
    t = tr["t_us"].astype(np.int64) * 1e-6
    if t[-1] < F.T_END_S - 1e-6:
        raise StackExperimentError(f"{flight_dir}: the run log ends at {t[-1]:g} s; paper-f needs the "
                                   f"full {F.T_END_S:g} s")
    sel = t > F.T_END_S - F.WINDOW_S - 1e-9
    # The first tick's command is the spooled-up ground command (no pose yet), not the controller's.
    after_first_tick = t > TICK_US * 1e-6 + 1e-9
    ref = (0.0, 0.0, -F.HOVER_ALT_M)
    rms, mx = {}, {}
    for a, col, r0 in zip(("x", "y", "z"), ("pn", "pe", "pd"), ref):
        e = tr[col][sel] - r0
        rms[a] = float(np.sqrt(np.mean(e * e)))
        mx[a] = float(np.max(np.abs(e)))
    from sitl.airframe import load_airframe

    u = np.column_stack([tr[f"u_{n}"][after_first_tick] for n in ("T_M", "T_T", "a", "b")])
    sat = F.saturated_fraction_of(u, load_airframe(F.AIRFRAME).control_limits)
    return {"rms_last30_m": rms, "max_last30_m": mx, "min_q0": min(1.0, float(np.min(tr["q0"]))),
            "min_TM_N": float(np.min(tr["u_T_M"][after_first_tick])), "diverged_at_s": None, "steps": int(len(t)),
            "saturated_fraction": sat, "perturbation": flown_perturbation(flight_dir)}


def paper_f_report(dirs: dict[str, Path]) -> tuple[dict[str, Any], list[list[Any]]]:
    """paper-f's report from the flights: paper_f.simulate's metrics keyed by case, and their table."""
    metrics: dict[str, Any] = {c: paper_f_flight_metrics(d) for c, d in dirs.items()}
    table: list[list[Any]] = [[
        "case", "rms x", "rms y", "rms z", "max x", "max y", "max z", "min q0", "min T_M", "saturated",
        "diverged at",
    ]]
    for c, m in metrics.items():
        rms, mx = m["rms_last30_m"], m["max_last30_m"]
        table.append([c, rms["x"], rms["y"], rms["z"], mx["x"], mx["y"], mx["z"], m["min_q0"], m["min_TM_N"],
                      m["saturated_fraction"], m["diverged_at_s"]])
    return metrics, table


def paper_f_figures(name: str, dirs: dict[str, Path], out_dir: Path) -> list[Path]:
    """The response of every case (:func:`deviation_figures`, cf. Figs 10.3-10.5) and Fig. 10.2, the exosystem
    disturbance d(t) (10.12-10.13) the simulator applied in these flights (truth log ``force_*``, N, NED; every
    case flies the same one, drawn from the first)."""
    from sitl.log import load_run
    from windhover.experiments.report import Panel, Trace, time_series_figure

    figs = deviation_figures(name, dirs, out_dir)
    if not dirs:
        return figs
    tr = load_run(next(iter(dirs.values())) / "sitl")["truth"]
    t = [float(v) * 1e-6 for v in tr["t_us"]]
    panels = [Panel(f"d_{ax} (N)", [Trace(f"d_{ax}", [float(v) for v in tr[col]], "-")])
              for ax, col in (("x", "force_n"), ("y", "force_e"), ("z", "force_d"))]
    figs.append(time_series_figure(out_dir / f"{name}-disturbance.png", t, panels,
                                   title=f"{name}: the exosystem disturbance (cf. Fig. 10.2)"))
    return figs


def _paper_f() -> StackExperiment:
    from windhover.experiments import paper_f as F

    return StackExperiment("paper-f", (F.T_END_S - F.WINDOW_S, F.T_END_S), PAPER_F_COMPARE,
                           evaluate=paper_f_report, plant=paper_f_plant, default_compare="adapt",
                           figures=paper_f_figures, campaign=CAMPAIGNS["paper-f"])


# scenario name -> one-line description (``windhover experiment list``; the registry's flown experiments)
DESCRIPTIONS = {
    "paper-a": "Paper A (ch. 5): LQR + trim feedforward (ANN surrogate) on bergen in x wind, Tables 5.1-5.3",
    "paper-e-gust": "Paper E (ch. 9): corona hovering at a fan switched on/off, inversion feedforward (9.26-9.38), "
                    "Figs 9.4-9.5",
    "paper-e-crosswind": "Paper E (ch. 9): corona flying sideways through a fan's jet, wind from a pre-flight map, "
                         "Figs 9.6-9.7",
    "paper-f": "Papers D/F (ch. 8, 10): adaptive internal-model hover in the exosystem wind, Figs 10.3-10.5",
}
def _paper_e_campaign(name: str, description: str, t_end_s: float, rms_window: str) -> CampaignDef:
    """A paper-e campaign: the Corona, fb / ff / ff_ext (FF_COMPARE["ff"]), the seed also drawing the wind."""
    fn = name.replace("-", "_")
    return CampaignDef(name=name, description=description, airframes=("corona",),
                       controllers=tuple(FF_COMPARE["ff"]), default_controller="ff", default_t_end_s=t_end_s,
                       min_t_end_s=3.0, max_t_end_s=t_end_s, random_wind=True, chunk=f"{fn}_chunk",
                       flight=f"{fn}_flight", rms_window=rms_window)


# The experiments' campaigns (windhover/campaign.py): the controllers are the cases of a comparison above.
CAMPAIGNS: dict[str, CampaignDef] = {c.name: c for c in (
    CampaignDef(
        name="paper-f",
        description="Papers D/F (sec. 10.4): internal-model hover of the simple helicopter in the "
                    "exosystem wind (10.12-10.13), plant parameters perturbed",
        airframes=("simple",), controllers=tuple(PAPER_F_COMPARE["adapt"]), default_controller="adapt_on",
        default_t_end_s=200.0, min_t_end_s=30.0, random_wind=False,
        chunk="paper_f_chunk", flight="paper_f_flight",
        batched_controllers=("adapt_on", "adapt_off", "measured")),
    _paper_e_campaign(
        "paper-e-gust",
        "Paper E (sec. 9.6, Figs 9.4-9.5): Corona hover in front of a fan switched on and off, PID alone (fb), "
        "with the thesis's inversion feedforward (ff: rotor only, one pass) or with the project's additions "
        "(ff_ext), Corona parameters perturbed, sensor noise seeded",
        22.0, "3 s to the end (the gust test window)"),
    _paper_e_campaign(
        "paper-e-crosswind",
        "Paper E (sec. 9.6, Figs 9.6-9.7): Corona flying sideways through a fan's jet on the wind map of a "
        "pre-flight survey, fb / ff / ff_ext as paper-e-gust, Corona parameters perturbed, sensor noise and "
        "survey seeded",
        18.0, "2 s to the end (the cross-wind test window)"),
)}

# scenario name -> experiment factory (lazy: no experiment module is imported until needed)
EXPERIMENTS = {"paper-e-gust": _paper_e_gust, "paper-e-crosswind": _paper_e_crosswind, "paper-a": _paper_a,
               "paper-f": _paper_f}


def experiment_for(scenario_name: str) -> StackExperiment | None:
    f = EXPERIMENTS.get(scenario_name)
    return f() if f is not None else None


def comparisons() -> str:
    """``scenario (--compare a, b)`` for every registered experiment, for error messages."""
    out = []
    for n in EXPERIMENTS:
        e = experiment_for(n)
        if e is not None:
            out.append(f"{n} (--compare {', '.join(e.compare)})")
    return ", ".join(out)


# --------------------------------------------------------------------------- logs -> metrics

@dataclass
class Samples:
    """One flight's samples at the control ticks, in the layout of ``paper_e.Flight``."""

    t: list[float]
    pos: list[tuple[float, float, float]]
    ref: list[tuple[float, float, float]]
    wind: list[tuple[float, float, float]]
    modes: list[str]


def read_ticks(path: Path) -> list[TickRow]:
    """The autopilot's ``ticks.csv`` (windlink/tick_log.py)."""
    try:
        return tick_log.read_ticks(path)
    except tick_log.TickLogError as exc:
        raise StackExperimentError(str(exc)) from None


def samples(flight_dir: Path) -> Samples:
    """Join the simulator's truth with the autopilot's reference at every control tick t_k."""
    import numpy as np

    from sitl.log import load_run

    run = load_run(flight_dir / "sitl")
    names = run.meta["state_names"][:3]
    tr = run["truth"]
    t_us = tr["t_us"].astype(np.int64)
    ticks = read_ticks(flight_dir / "autopilot" / "ticks.csv")
    out = Samples([], [], [], [], [])
    # A truth row is logged after each physics step with the time it reached: the row at t_k is the
    # state at the start of tick k, which is what the direct-mode loop records.
    for row in ticks:
        tk = row.t_us
        i = int(np.searchsorted(t_us, tk))
        if i >= len(t_us) or t_us[i] != tk:
            continue  # t_0 (no step before it) or past the end of the log
        out.t.append(tk * 1e-6)
        out.pos.append((float(tr[names[0]][i]), float(tr[names[1]][i]), float(tr[names[2]][i])))
        out.ref.append(row.ref)
        out.wind.append((float(tr["wind_n"][i]), float(tr["wind_e"][i]), float(tr["wind_d"][i])))
        out.modes.append(row.mode)
    if not out.t:
        raise StackExperimentError(f"{flight_dir}: the tick log and the run log share no control tick")
    return out


def deviation_metrics(s: Samples, window: tuple[float, float] | None) -> dict[str, Any]:
    """Paper E's measures over the ticks in ``window`` (s; None: the ticks the autopilot holds or flies a
    set-point): the distance of the true position from the reference, its maximum ``peak_dev_m`` and RMS
    ``rms_dev_m``, and per axis (``peak_axis_m``, ``rms_axis_m``)."""
    if window is None:
        flying = [t for t, m in zip(s.t, s.modes) if m in FLYING_MODES]
        if not flying:
            raise StackExperimentError("the autopilot never held or flew a set-point: nothing to measure")
        window = (flying[0], flying[-1])
    if not any(window[0] <= t <= window[1] for t in s.t):
        raise StackExperimentError(f"no control tick inside the metric window {window} s")
    dev: list[float] = []
    ax: tuple[list[float], list[float], list[float]] = ([], [], [])
    for t, p, r in zip(s.t, s.pos, s.ref):
        if window[0] <= t <= window[1]:
            d = (p[0] - r[0], p[1] - r[1], p[2] - r[2])
            dev.append(math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]))
            for i in range(3):
                ax[i].append(d[i])
    n = len(dev)
    return {"peak_dev_m": max(dev), "rms_dev_m": math.sqrt(sum(d * d for d in dev) / n),
            "peak_axis_m": {k: max(abs(v) for v in a) for k, a in zip("xyz", ax)},
            "rms_axis_m": {k: math.sqrt(sum(v * v for v in a) / n) for k, a in zip("xyz", ax)}}


def _summary(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def stack_counters(flight_dir: Path) -> dict[str, Any]:
    sim = _summary(flight_dir / "sitl" / "summary.json")
    ap = _summary(flight_dir / "autopilot" / "summary.json")
    rej = sim.get("rejected", {})
    return {"rtf": sim.get("rtf"), "t_end_s": sim.get("t_end_s"), "rc_frames": sim.get("rx_frames"),
            "rc_rejected": sum(v for k, v in rej.items() if k != "ignored_message"),
            "resends": sim.get("resends"), "stale_acks": sim.get("stale_acks"),
            "overruns": sim.get("overruns"), "failsafe_entries": sim.get("failsafe_entries"),
            "autopilot_ticks": ap.get("ticks"), "deadline_misses": ap.get("deadline_misses")}


# --------------------------------------------------------------------------- the run

def run(base: Any, res: Any, compare: str | None, timeout_s: float, fly: Callable[..., Any],
        quiet: bool = False, mode: str = "stack", figures: bool = False,
        fly_cases: Callable[[list[Any], float, bool], list[Any]] | None = None) -> ExperimentResult:
    """Fly every case with ``fly`` (the launcher's ``fly_headless`` through the processes, or direct
    mode's ``windhover.direct.fly_spec``, passed in so that this module and the launcher do not import
    each other), or all of them with ``fly_cases`` (specs, timeout, quiet -> flights in that order: the
    launcher's ``fly_headless_cases``, which flies lockstep cases at once), and build the report: the
    metrics, and under ``metadata`` how it was flown (``mode``, the wall time per case and the processes'
    counters under ``stack``).

    ``base`` is the :class:`windhover.launch.StackSpec` of the command line, ``res`` its
    :class:`windhover.launch.Resolved` names; ``figures`` draws the experiment's figures into the
    run directory."""
    exp = experiment_for(res.scenario_name)
    if compare is not None:
        if exp is None or compare not in exp.compare:
            raise StackExperimentError(f"scenario {res.scenario_name!r} has no --compare {compare}; "
                                       f"comparisons exist for: {comparisons()}")
        cases = exp.compare[compare]
    else:
        label = CTL_FF_CASE.get(base.params.get("CTL_FF", 0.0), "run")
        cases = {label: {}}
    window = exp.window if exp is not None else None
    shared: dict[str, float] = {}
    ap_args: tuple[str, ...] = ()
    if exp is not None and exp.setup is not None:
        base.run_dir.mkdir(parents=True, exist_ok=True)
        shared, ap_args = exp.setup(base.run_dir, base.seed)
    specs: dict[str, Any] = {}
    for case, params in cases.items():
        spec = dataclasses.replace(base, run_dir=base.run_dir / case if len(cases) > 1 else base.run_dir,
                                   params={**base.params, **shared, **params},
                                   autopilot_args=(*base.autopilot_args, *ap_args))
        plant = exp.plant(compare, case, base.seed, base.airframe) if exp is not None and exp.plant else {}
        if plant:
            # Only the simulator reads the scenario: the autopilot keeps the airframe file's values.
            from sitl.scenario import with_plant

            spec = dataclasses.replace(spec, scenario=str(with_plant(base.scenario, plant,
                                                                     spec.run_dir / "scenario.toml")))
        specs[case] = spec
    if fly_cases is not None:
        flights = dict(zip(specs, fly_cases(list(specs.values()), timeout_s, quiet)))
    else:
        flights = {case: fly(spec, timeout_s, quiet=quiet) for case, spec in specs.items()}
    dirs = {case: spec.run_dir for case, spec in specs.items()}
    wall = {case: flights[case].wall_s for case in specs}
    counters = {case: stack_counters(spec.run_dir) for case, spec in specs.items()}
    if exp is not None and exp.evaluate is not None:
        metrics, table = exp.evaluate(dirs)
    else:
        metrics, table = deviation_report(dirs, window)
    stack = {"clock": base.clock if mode == "stack" else "lockstep", "window_s": list(window) if window else None,
             "cases": {c: _finite(v) for c, v in counters.items()}}
    name = exp.name if exp is not None else f"launch-{res.scenario_name}"
    figs: list[Path] = []
    if figures:
        draw = exp.figures if exp is not None and exp.figures is not None else deviation_figures
        figs = draw(name, dirs, base.run_dir)
    result = ExperimentResult(name, metrics, figs, table,
                              {"mode": mode, "scenario": res.scenario, "airframe": res.airframe,
                               "clock": stack["clock"], "compare": compare, "wall_s": wall, "stack": stack})
    result.save(base.run_dir, seed=base.seed,
                options={"clock": base.clock, "compare": compare, "controller": base.controller,
                         "params": dict(base.params)})
    return result


def deviation_report(dirs: dict[str, Path], window: tuple[float, float] | None
                     ) -> tuple[dict[str, Any], list[list[Any]]]:
    """Paper E's metrics (and the default for any scenario) for the flights in ``dirs`` (case -> dir)."""
    per: dict[str, dict[str, Any]] = {}
    max_wind = 0.0
    for case, d in dirs.items():
        s = samples(d)
        per[case] = deviation_metrics(s, window)
        max_wind = max(max_wind, max(math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2) for w in s.wind))
    metrics: dict[str, Any] = {k: {c: per[c][k] for c in per}
                               for k in ("peak_dev_m", "rms_dev_m", "peak_axis_m", "rms_axis_m")}
    if "fb" in per and "ff" in per:
        metrics["reduction_pct"] = {
            "peak": 100.0 * (1.0 - per["ff"]["peak_dev_m"] / per["fb"]["peak_dev_m"]),
            "rms": 100.0 * (1.0 - per["ff"]["rms_dev_m"] / per["fb"]["rms_dev_m"]),
        }
    metrics["max_wind_m_s"] = max_wind
    table = [["run", "peak_dev_m", "rms_dev_m", "peak x", "peak y", "peak z"]]
    for c, m in per.items():
        pa = m["peak_axis_m"]
        table.append([c, m["peak_dev_m"], m["rms_dev_m"], pa["x"], pa["y"], pa["z"]])
    return metrics, table


def deviation_figures(name: str, dirs: dict[str, Path], out_dir: Path) -> list[Path]:
    """The response of every case: true position minus the reference at the control ticks, per axis
    (cf. Figs 9.4, 9.6, 10.3-10.5), and the true wind at the helicopter."""
    from windhover.experiments.report import Panel, Trace, time_series_figure

    ser = {c: samples(d) for c, d in dirs.items()}
    styles = ("-", "--", ":", "-.")
    t = next(iter(ser.values())).t if ser else []
    n = min(len(s.t) for s in ser.values()) if ser else 0
    panels = [Panel(f"{ax} dev (m{', down' if i == 2 else ''})",
                    [Trace(c, [s.pos[k][i] - s.ref[k][i] for k in range(n)], styles[j % 4])
                     for j, (c, s) in enumerate(ser.items())])
              for i, ax in enumerate(("x", "y", "z"))]
    first = next(iter(ser.values())) if ser else None
    if first is not None:
        panels.append(Panel("wind at helicopter (m/s)", [Trace(lbl, [first.wind[k][i] for k in range(n)], st)
                                                         for i, lbl, st in ((0, "north", "-"), (1, "east", "--"),
                                                                            (2, "down", ":"))]))
    return [time_series_figure(out_dir / f"{name}-response.png", list(t[:n]), panels,
                               title=f"{name}: response of each case")]


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    """Counters for the report: JSON has no NaN / inf (a run too short for a real time factor)."""
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in d.items()}
