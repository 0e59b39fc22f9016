"""Paper E (thesis ch. 9, sec. 9.6): the Corona's gust and cross-wind flight tests.

Both tests fly the autopilot's gain-scheduled PID cascade (:mod:`autopilot.control.corona_pid`) with and
without the model-inversion feedforward (:mod:`autopilot.control.inversion_ff`, eq. 9.26-9.38, fixed-pitch
variant 9.38) against the ``corona`` plant in the simulated lab, through the one control path (the scenarios
sitl/scenarios/paper-e-gust.toml and paper-e-crosswind.toml, the cases of windhover/stack_experiments.py,
flown by windhover/direct.py or the processes). The controllers see only what the lab's sensors give:
Vicon-like poses (100 Hz, through the autopilot's pose filter) and R.M. Young 81000 samples (32 Hz).

* ``paper-e-gust`` (Figs 9.4-9.5): the Corona hovers 1.5 m up, 2 m in front of fan 1 with its nose to the
  fan; a twin fan 5 m to the east, switched with it, blows on the mast anemometer placed 2 m in front of it
  ("the sensor will (ideally) see the same wind as the helicopter"); the fans go on and off in rapid
  succession (:data:`GUST_EVENTS`).
* ``paper-e-crosswind`` (Figs 9.6-9.7): the Corona flies sideways (east, nose north to the fan) through the
  jet of a fan 2.5 m north of its path. Before the flight the anemometer surveys the corridor on a grid of
  stations (:func:`survey_corridor`: 1 s of 32 Hz samples each, the fan running); in flight the wind is the
  bilinear interpolation of that map at the estimated position (:class:`autopilot.estimation.WindMap`).

This module holds the experiment's lab layout, the corridor survey and the autopilot's nominal model
``autopilot/data/corona_nominal.json``, made from the airframe by :func:`nominal_from_model`
(``python -m windhover.experiments.paper_e --write-nominal``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
from pathlib import Path
from typing import Any

from autopilot.control.rotor_model import (
    DEFAULT_NOMINAL,
    CoronaNominal,
    DriveNominal,
    FuselageNominal,
    HoverTrim,
    RotorNominal,
    TailNominal,
    nominal_to_dict,
    omega_for_throttle,
    steady_load,
)
from autopilot.estimation import WindMap
from windlink.frames import euler_from_quat

AIRFRAME = "corona"
RHO = 1.225
HOVER_NED = (0.0, 0.0, -1.5)
FAN_SETTING = 1.0
# Gust test: fan switching times (s) and the metric window.
GUST_EVENTS = ((4.0, "on"), (7.0, "off"), (9.0, "on"), (12.0, "off"))
GUST_T_END = 22.0
GUST_WINDOW = (3.0, 22.0)
# Cross-wind test: path from y0 to y1 at speed along east, starting at t_start.
CROSS_Y0, CROSS_Y1, CROSS_SPEED, CROSS_T_START = -3.5, 3.5, 0.6, 2.0
CROSS_FAN_NORTH = 2.5
CROSS_T_END = 18.0
CROSS_WINDOW = (2.0, 18.0)
SURVEY_NORTH = (-0.6, -0.3, 0.0, 0.3, 0.6)
SURVEY_EAST_STEP = 0.25
SURVEY_SECONDS = 1.0


# --------------------------------------------------------------------------- nominal data file

def nominal_from_model(model: Any) -> CoronaNominal:
    """The autopilot's nominal Corona from the airframe model: its parameters and its hover trim."""
    from sitl.trim import solve_trim

    p = model.params
    mr, tr, dr, fb = p.main_rotor, p.tail_rotor, p.drive, p.flybar
    main = RotorNominal(mr.radius, mr.chord, mr.blades, mr.lift_slope, mr.cd0, mr.pitch, mr.twist)
    tail = TailNominal(RotorNominal(tr.radius, tr.chord, tr.blades, tr.lift_slope, tr.cd0, 0.0, 0.0),
                       tr.gear_ratio, tr.arm, tr.height)
    j_eff = (mr.blades * mr.blade_inertia + fb.inertia + dr.motor_inertia * dr.gear_ratio ** 2
             + tr.inertia * tr.gear_ratio ** 2)
    drive = DriveNominal(dr.supply_voltage, dr.wire_resistance + dr.motor_resistance, dr.back_emf,
                         dr.friction, dr.gear_ratio, dr.efficiency, j_eff)
    fus = FuselageNominal(p.fuselage.area_x, p.fuselage.area_y, p.fuselage.area_z)
    trim = solve_trim(model)
    roll, pitch, _ = euler_from_quat(trim.state[6:10])
    # What a lab measures of the hover: the trim controls (stick positions) and the attitude (Vicon). The
    # rotor speed is not measured (sec. 9.6): it is the nominal model's steady speed at the hover throttle,
    # so that the autopilot's model is consistent in itself (the plant's own trim speed differs by its model
    # error, 1.6 %: docs/airframes/corona.md).
    hover0 = HoverTrim(trim.u[0], trim.u[1], trim.u[2], trim.u[3], roll, pitch, trim.state[14], 1.0)
    nom = CoronaNominal(model.name, RHO, p.body.mass, p.body.jxx, p.body.jyy, p.body.jzz,
                        mr.hub_height, mr.hub_stiffness, main, tail, drive, fus, mr.cyclic_limit,
                        (tr.pitch_min, tr.pitch_max), hover0)
    omega = omega_for_throttle(nom, trim.u[0], trim.u[1], trim.u[2], 0.0, 0.0, 0.0)
    nom = dataclasses.replace(nom, hover=dataclasses.replace(hover0, omega=omega))
    hover0 = nom.hover
    # Rotor-speed mode at hover: J dOmega/dt = tau_motor(d, Omega) - Q_load(Omega), linearised.
    ng = dr.gear_ratio
    dtau = -ng * ng * (dr.efficiency * dr.back_emf * dr.back_emf / drive.resistance + dr.friction)
    h = 1e-3 * omega
    dq = (steady_load(nom, omega + h, trim.u[1], trim.u[2], 0.0, 0.0, 0.0)[1]
          - steady_load(nom, omega - h, trim.u[1], trim.u[2], 0.0, 0.0, 0.0)[1]) / (2.0 * h)
    tau = j_eff / (dq - dtau)
    return dataclasses.replace(nom, hover=dataclasses.replace(hover0, omega_time_constant=tau))


def nominal_dict(model: Any | None = None) -> dict[str, Any]:
    """The content of ``autopilot/data/corona_nominal.json`` for the shipped airframe."""
    from sitl.airframe import load_airframe

    m = model if model is not None else load_airframe(AIRFRAME)
    src = ("windhover.experiments.paper_e.nominal_from_model(load_airframe('corona')): the parameters of "
           "sitl/airframes/corona.toml and its still-air hover trim (sitl.trim.solve_trim)")
    return nominal_to_dict(nominal_from_model(m), src)


def write_nominal(path: str | Path = DEFAULT_NOMINAL) -> Path:
    p = Path(path)
    p.write_text(json.dumps(nominal_dict(), indent=2, sort_keys=False) + "\n")
    return p


def survey_corridor(seed: int = 0) -> tuple[WindMap, list[tuple[float, float, float]], list[Any]]:
    """The pre-flight map (sec. 9.6): the 81000 on a stand at each grid station, fan running."""
    import numpy as np

    from sitl.scenario import load_scenario
    from sitl.sensors import Young81000, Young81000Params
    from sitl.wind import wind_from_config

    sc = load_scenario("paper-e-crosswind")   # the fan of the flight, running
    rng = np.random.default_rng([seed, 9])
    wind = wind_from_config(json.loads(json.dumps(sc.wind)), "<paper-e>", rng.spawn(1)[0])
    hx, _, hz = HOVER_NED
    n_e = int(round((CROSS_Y1 - CROSS_Y0 + 1.0) / SURVEY_EAST_STEP)) + 1
    east = [CROSS_Y0 - 0.5 + i * SURVEY_EAST_STEP for i in range(n_e)]
    rate = 200.0
    steps = int(round(SURVEY_SECONDS * rate))
    positions, velocities = [], []
    x_dummy = [0.0] * 31   # the corona state (the mast sensor reads none of it)
    for dn in SURVEY_NORTH:
        for e in east:
            pos = (hx + dn, e, hz)
            s = Young81000(Young81000Params(mount="mast", rate_hz=32.0, position_ned=pos, allow_jitter=True),
                           rate, rng.spawn(1)[0])
            for k in range(1, steps + 1):
                for smp in s.update(int(k * 1e6 / rate), x_dummy, lambda p: wind.velocity(0.0, p)):
                    positions.append(pos)
                    velocities.append(smp.velocity)
    return WindMap.grid(positions, velocities), positions, velocities


# --------------------------------------------------------------------------- feedforward model error

MODEL_ERROR_WINDS = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0)


def model_error_rows(winds: tuple[float, ...] = MODEL_ERROR_WINDS) -> list[dict[str, float]]:
    """The feedforward's model against the plant, trimmed in a head wind (the gust test's geometry).

    For each wind speed w (m/s, blowing at the nose: wind_ned = (-w, 0, 0), heading north) the plant is
    trimmed (:func:`sitl.trim.solve_trim`); at the plant's trimmed rotor speed, blade cyclic and hub air
    velocity the autopilot's rotor model (:func:`autopilot.control.rotor_model.rotor`, the closed forms
    9.15-9.25 the feedforward inverts) gives its thrust, torque and steady disc tilt, next to the
    plant's. Then the feedforward itself, at the still-air hover trim with the wind measured: its throttle
    and longitudinal cyclic changes (``d_*_ff1``: one pass, the thesis; ``d_*_ff4``: four passes, ``_ext``:
    four passes and the fuselage term) against the trim changes the plant needs (``d_*_trim``), and the
    plant's fuselage drag against its rotor's in-plane force."""
    from autopilot.control import rotor_model as RM
    from autopilot.control.inversion_ff import fixed_pitch_feedforward
    from sitl.airframe import load_airframe
    from sitl.trim import solve_trim
    from windlink.frames import ned_to_body

    m = load_airframe(AIRFRAME)
    nom = nominal_from_model(m)
    h0 = solve_trim(m)
    rows = []
    for w in winds:
        tr = solve_trim(m, wind_ned=(-w, 0.0, 0.0))
        o = tr.outputs
        x = tr.state
        q = x[6:10]
        air = ned_to_body(q, (x[3] + w, x[4], x[5]))
        hh = m.params.main_rotor.hub_height
        ux, uy, uz = air[0] - x[11] * hh, air[1] + x[10] * hh, air[2]
        om = o["rotor_speed_rad_s"]
        ro = RM.rotor(nom.main, RHO, om, nom.main.pitch, o["blade_cyclic_lat_rad"], o["blade_cyclic_lon_rad"],
                      ux, uy, uz)
        wind_b = ned_to_body(h0.state[6:10], (-w, 0.0, 0.0))
        hv = nom.hover
        ffs = {}
        for tag, passes, fus in (("ff1", 1, False), ("ff4", 4, False), ("ext", 4, True)):
            try:
                ff = fixed_pitch_feedforward(nom, hv.throttle, hv.lateral, hv.longitudinal, (0.0, 0.0, 0.0),
                                             wind_b, passes, fus)
                ffs[tag] = (ff.d_thrust_control, ff.d_lon)
            except ValueError:
                ffs[tag] = (math.nan, math.nan)
        rows.append({
            "wind_m_s": w,
            "thrust_plant_N": o["thrust_main_N"], "thrust_model_N": ro.thrust,
            "torque_plant_Nm": o["torque_main_Nm"], "torque_model_Nm": ro.torque,
            "b_lon_plant_rad": o["flap_lon_rad"], "b_lon_model_rad": ro.b_lon,
            "b_lat_plant_rad": o["flap_lat_rad"], "b_lat_model_rad": ro.b_lat,
            "rotor_force_x_N": o["force_main_x_N"], "fuselage_drag_x_N": o["fuselage_drag_x_N"],
            "d_throttle_trim": tr.u[0] - h0.u[0], "d_throttle_ff1": ffs["ff1"][0],
            "d_throttle_ff4": ffs["ff4"][0], "d_throttle_ext": ffs["ext"][0],
            "d_lon_trim_rad": tr.u[2] - h0.u[2], "d_lon_ff1_rad": ffs["ff1"][1],
            "d_lon_ff4_rad": ffs["ff4"][1], "d_lon_ext_rad": ffs["ext"][1],
            "pitch_trim_rad": tr.pitch,
        })
    return rows


def _pct(a: float, b: float) -> str:
    return f"{100.0 * (b - a) / a:+.1f} %" if a != 0.0 else "-"


def model_error_markdown(rows: list[dict[str, float]] | None = None) -> str:
    """:func:`model_error_rows` as the two tables of docs/airframes/corona.md "Model error"."""
    rows = rows if rows is not None else model_error_rows()
    deg = 180.0 / math.pi
    out = ["| wind (m/s) | thrust plant / model (N) | torque plant / model (N m) | b_lon plant / model (deg) "
           "| b_lat plant / model (deg) | rotor F_x / fuselage drag x (N) |",
           "|---|---|---|---|---|---|"]
    for r in rows:
        out.append(
            f"| {r['wind_m_s']:.0f} | {r['thrust_plant_N']:.3f} / {r['thrust_model_N']:.3f} "
            f"({_pct(r['thrust_plant_N'], r['thrust_model_N'])}) "
            f"| {r['torque_plant_Nm']:.4f} / {r['torque_model_Nm']:.4f} "
            f"({_pct(r['torque_plant_Nm'], r['torque_model_Nm'])}) "
            f"| {r['b_lon_plant_rad'] * deg:.2f} / {r['b_lon_model_rad'] * deg:.2f} "
            f"| {r['b_lat_plant_rad'] * deg:.2f} / {r['b_lat_model_rad'] * deg:.2f} "
            f"| {r['rotor_force_x_N']:.3f} / {r['fuselage_drag_x_N']:.3f} |")
    out += ["", "| wind (m/s) | d throttle: trim / ff 1 pass / ff 4 passes / ff_ext "
            "| d lon (deg): trim / ff 1 pass / ff 4 passes / ff_ext | trim pitch (deg) |", "|---|---|---|---|"]
    for r in rows:
        out.append(
            f"| {r['wind_m_s']:.0f} | {r['d_throttle_trim']:+.4f} / {r['d_throttle_ff1']:+.4f} / "
            f"{r['d_throttle_ff4']:+.4f} / {r['d_throttle_ext']:+.4f} "
            f"| {r['d_lon_trim_rad'] * deg:+.2f} / {r['d_lon_ff1_rad'] * deg:+.2f} / "
            f"{r['d_lon_ff4_rad'] * deg:+.2f} / {r['d_lon_ext_rad'] * deg:+.2f} | {r['pitch_trim_rad'] * deg:+.2f} |")
    return "\n".join(out) + "\n"


# The tail's winds: at the nose (the gust test's), from the right (the tail rotor "climbs": more pitch) and
# from the left (it "descends" into its own wake: momentum theory's vortex-ring region near 1-2 v_h).
TAIL_WIND_DIRECTIONS = {"head": (-1.0, 0.0), "right": (0.0, -1.0), "left": (0.0, 1.0)}


def tail_model_error_rows(winds: tuple[float, ...] = MODEL_ERROR_WINDS) -> list[dict[str, Any]]:
    """The tail rotor of the plant against the closed forms (9.23)-(9.29) applied to the tail, trimmed in wind.

    The feedforward leaves the tail to the feedback (sec. 9.4: "control of the tail will be neglected"); what
    it knows of the tail is :func:`autopilot.control.rotor_model.tail_torque` (thrust Q_M / l_T, momentum
    inflow, its torque on the drive). For each direction of :data:`TAIL_WIND_DIRECTIONS` and speed the plant
    is trimmed (heading north); at its trimmed tail pitch, tail rotor speed and tail hub air velocity (tail
    frame x_t = x, y_t = z, z_t = -y of the body) the closed forms give the thrust and yaw moment -l_T T
    (``*_model``) next to the plant's quadrature (``*_plant``: thrust, and the yaw moment with the rigid hub's
    moment), the pitch the closed forms need for the plant's thrust (the inversion 9.29-9.30 a tail
    feedforward would make) and the feedforward's tail torque for the plant's main-rotor torque."""
    from autopilot.control import rotor_model as RM
    from sitl.airframe import load_airframe
    from sitl.trim import TrimError, solve_trim
    from windlink.frames import ned_to_body

    m = load_airframe(AIRFRAME)
    nom = nominal_from_model(m)
    tr_p = m.params.tail_rotor
    tail_nom = nom.tail.rotor
    rows: list[dict[str, Any]] = []
    for direction, (dn, de) in TAIL_WIND_DIRECTIONS.items():
        for w in winds:
            if w == 0.0 and direction != "head":
                continue
            wind = (dn * w, de * w, 0.0)
            try:
                tr = solve_trim(m, wind_ned=wind)
            except TrimError as exc:
                rows.append({"direction": direction, "wind_m_s": w, "trim_error": str(exc),
                             "saturated": ", ".join(exc.saturated) or "?"})
                continue
            o, x = tr.outputs, tr.state
            bx, by, bz = ned_to_body(x[6:10], (x[3] - wind[0], x[4] - wind[1], x[5] - wind[2]))
            p_, q_, r_ = x[10], x[11], x[12]
            tux, tuy, tuz = bx - q_ * tr_p.height, by - r_ * tr_p.arm + p_ * tr_p.height, bz + q_ * tr_p.arm
            om_t = o["tail_rotor_speed_rad_s"]
            pitch = tr.u[3]
            ro = RM.rotor(tail_nom, RHO, om_t, pitch, 0.0, 0.0, tux, tuz, -tuy)
            t_plant = o["thrust_tail_N"]
            vh2 = tux * tux + tuz * tuz
            vi_need = RM.solve_induced(t_plant, 0.0, 2.0 * RHO * tail_nom.area, vh2, -tuy)
            pitch_model = RM.collective_for_thrust(tail_nom, RHO, t_plant, vi_need, om_t, 0.0, 0.0, tux, tuz, -tuy)
            rows.append({
                "direction": direction, "wind_m_s": w,
                "tail_pitch_plant_rad": pitch, "tail_pitch_model_rad": pitch_model,
                "thrust_tail_plant_N": t_plant, "thrust_tail_model_N": ro.thrust,
                "yaw_moment_plant_Nm": o["yaw_moment_tail_Nm"], "yaw_moment_model_Nm": -nom.tail.arm * ro.thrust,
                "torque_tail_plant_Nm": o["torque_tail_Nm"],
                "torque_tail_model_Nm": RM.tail_torque(nom, o["rotor_speed_rad_s"], o["torque_main_Nm"], tux, tuy, tuz),
                "induced_tail_plant_m_s": o["induced_velocity_tail_m_s"], "induced_tail_model_m_s": ro.vi,
            })
    return rows


def tail_model_error_markdown(rows: list[dict[str, Any]] | None = None) -> str:
    """:func:`tail_model_error_rows` as the tail table of docs/airframes/corona.md "Model error"."""
    rows = rows if rows is not None else tail_model_error_rows()
    deg = 180.0 / math.pi
    out = ["| wind from, m/s | tail pitch (deg) | thrust plant / model at that pitch (N) "
           "| yaw moment plant / model (N m) | pitch for the plant's thrust: model (deg) "
           "| tail torque plant / feedforward (N m) | tail inflow plant / model (m/s) |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        if "trim_error" in r:
            out.append(f"| {r['direction']} {r['wind_m_s']:.0f} | no trim within the control limits "
                       f"(saturated: {r['saturated']}) | | | | | |")
            continue
        out.append(
            f"| {r['direction']} {r['wind_m_s']:.0f} | {r['tail_pitch_plant_rad'] * deg:.2f} "
            f"| {r['thrust_tail_plant_N']:.3f} / {r['thrust_tail_model_N']:.3f} "
            f"({_pct(r['thrust_tail_plant_N'], r['thrust_tail_model_N'])}) "
            f"| {r['yaw_moment_plant_Nm']:.4f} / {r['yaw_moment_model_Nm']:.4f} "
            f"| {r['tail_pitch_model_rad'] * deg:.2f} "
            f"| {r['torque_tail_plant_Nm']:.5f} / {r['torque_tail_model_Nm']:.5f} "
            f"({_pct(r['torque_tail_plant_Nm'], r['torque_tail_model_Nm'])}) "
            f"| {r['induced_tail_plant_m_s']:.2f} / {r['induced_tail_model_m_s']:.2f} |")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- paired campaigns

FLOOR_DEV_M = 1.2


def _campaign_runs(path: str | Path) -> dict[int, dict[str, Any]]:
    runs = {}
    for f in sorted((Path(path) / "runs").glob("*.json")):
        r = json.loads(f.read_text())
        runs[int(r["seed"])] = r
    return runs


def pair_campaigns(fb_dir: str | Path, ff_dirs: dict[str, str | Path]) -> dict[str, Any]:
    """Paired comparison of ``windhover campaign`` directories flown with the same scenario, uncertainty and
    base seed (so the same seed is the same perturbed plant and the same sensor noise, see
    ``windhover.campaign.paper_e_gust_chunk``): for each feedforward case the fraction of plants in which it
    reduces the peak and the RMS deviation against ``fb``, and the median and worst relative change
    (per cent; negative = better). A crashed flight counts as not reduced."""
    fb = _campaign_runs(fb_dir)
    out: dict[str, Any] = {}
    for case, d in ff_dirs.items():
        ff = _campaign_runs(d)
        seeds = sorted(set(fb) & set(ff))
        res: dict[str, Any] = {"runs": len(seeds)}
        # Hover 1.5 m up: a vertical deviation over FLOOR_DEV_M means the flight sank to the floor.
        for tag, runs in (("floor_fb", fb), ("floor", ff)):
            res[tag] = sum(1 for sd in seeds
                           if (runs[sd].get("peak_axis_m") or {}).get("z", math.inf) > FLOOR_DEV_M)
        for key in ("peak_m", "rms_m"):
            ch = []
            for sd in seeds:
                a, b = fb[sd].get(key), ff[sd].get(key)
                ch.append(math.inf if (a is None or b is None) else 100.0 * (b - a) / a)
            fin = sorted(c for c in ch if math.isfinite(c))
            res[key] = {
                "reduced_fraction": sum(1 for c in ch if c < 0.0) / len(ch) if ch else math.nan,
                "median_change_pct": statistics.median(fin),
                "best_change_pct": fin[0], "worst_change_pct": max(ch),
            }
        out[case] = res
    return out


def pair_markdown(name: str, paired: dict[str, Any]) -> str:
    lines = [f"| {name} | runs | peak reduced in | peak change median / best / worst | rms reduced in "
             "| rms change median / best / worst | sank to the floor (ff / fb) |", "|---|---|---|---|---|---|---|"]
    for case, r in paired.items():
        cells = []
        for d in (r["peak_m"], r["rms_m"]):
            cells.append(f"{100 * d['reduced_fraction']:.0f} % | {d['median_change_pct']:+.1f} / "
                         f"{d['best_change_pct']:+.1f} / {d['worst_change_pct']:+.1f} %")
        lines.append(f"| {case} vs fb | {r['runs']} | {cells[0]} | {cells[1]} | {r['floor']} / {r['floor_fb']} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    if "--write-nominal" in sys.argv:
        print(write_nominal())
    if "--model-error" in sys.argv:
        print(model_error_markdown(), end="")
        print()
        print(tail_model_error_markdown(), end="")
    if "--pair-campaigns" in sys.argv:
        # --pair-campaigns NAME FB_DIR FF_DIR FF_EXT_DIR: campaigns of the same scenario, uncertainty and seed.
        i = sys.argv.index("--pair-campaigns")
        name, fb_dir, ff_dir, ext_dir = sys.argv[i + 1:i + 5]
        print(pair_markdown(name, pair_campaigns(fb_dir, {"ff": ff_dir, "ff_ext": ext_dir})), end="")
