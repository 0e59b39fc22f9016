"""Paper A explained: which mechanism gives v_y and v_z the opposite sign to the thesis's Table 5.2.

The thesis (Table 5.2) has the trim feedforward worsen v_y by 3 % and v_z by 25 % while it improves
x, y, z and v_x; ours improves every axis. The thesis publishes neither its model (ref. [11]) nor
its LQR weights nor its wind record, so each candidate is changed here one at a time, and the
experiment's two cases (``fb``, ``ff``) are flown again through the one control path
(:func:`windhover.direct.fly_spec`, the autopilot's own LQR and feedforward of autopilot/), measured by
the paper-a experiment's own functions (:func:`windhover.stack_experiments.paper_a_series`,
:func:`~windhover.stack_experiments.paper_a_improvement`): Imp (5.7) of x, y, z, v_x, v_y, v_z as
Table 5.2 defines it.

What a variant may change (:class:`Variant`):

* ``weights``: the LQR redesigned with other Bryson weights (``windhover.design.design_lqr``);
* ``plant``: parameters of the simulated plant (the scenario's ``[plant]``) and, so that the
  controller's model stays the plant (as in the baseline), the LQR and the surrogate redesigned on it;
* ``wind``: another synthetic record (``windhover.design.synthesize_wind_record``), the surrogate
  retrained on it (as the thesis trained on its record), its own strongest window;
* ``wind_jitter_m_s``: the record with seeded white noise of that rms added to each 4 Hz sample (the
  small-scale roof turbulence and sensor noise a real WindSonic record holds and the Dryden recipe,
  whose length scale at a 15 m roof is ~90 m, does not), surrogate retrained likewise;
* ``sensor``: the feedforward's wind from the thesis's Gill WindSonic (2-D, 4 Hz) instead of the
  32 Hz R.M. Young, or from an R.M. Young on board (``onboard_ideal``, ``onboard_mast``): it reads the
  air relative to the helicopter (the wind less the vehicle's velocity, its rotation about the sensor's
  lever arm and, where modelled, the rotor's downwash), uncorrected, as the autopilot's core hands a
  body-frame reading to the feedforward; the feedforward then has a feedback path through the
  vehicle's motion;
* ``window``: the metrics over the whole record instead of the 30 s of the strongest wind;
* ``ff_scale`` / ``ff_controls`` / ``ff_gain``: the surrogate's output layer scaled (a surrogate error of
  that size, Table 5.1's measure reported), zeroed for some controls (which controls carry the
  improvement) or scaled per control (a feedforward model whose wind dependence of that control is
  off by the factor: e.g. a translational lift 50 % weaker or stronger than the plant's);
* ``metric``: Imp from the simulator's truth (the default) or from the autopilot's own estimate (its
  PoseFilter on the Vicon-like pose, with the pose's noise and latency; ``ticks.csv`` at the 50 Hz
  ticks), as the thesis's flight data came from the lab's state estimator.

The autopilot flies a variant's design files from ``--design-dir`` (the shipped names in another
directory); nothing else of the control path differs. The variant ``baseline`` changes nothing and is
flown through the same variant path: its row must equal the paper-a experiment's own numbers to the
last bit (``baseline_equals_experiment`` in the report; tests/control/test_paper_a_sensitivity.py).

Run: ``windhover experiment run paper-a -o sensitivity=true`` (the paper-a report plus
``metrics["sensitivity"]`` and its table), or :func:`run_variants` from Python.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from windhover import design as dsg
from windhover.design import LqrWeights, WindRecordSpec

SCENARIO_FILE = dsg.ROOT / "sitl" / "scenarios" / "paper-a.toml"
SHIPPED_WIND_LINE = 'file = "../data/paper_a_wind.csv"'
YOUNG_BLOCK_START = "[sensors.anemometer]"
CONTROLS = ("collective", "lateral", "longitudinal", "tail")
STATES = ("x", "y", "z", "vx", "vy", "vz")
THESIS_SOURCE = "thesis Table 5.2 (line 646 of the thesis text), Figs 5.10-5.21"
SENSORS = ("young81000", "windsonic", "onboard_ideal", "onboard_mast")
METRICS = ("truth", "estimate")
# On-board R.M. Young 81000 mountings ([sensors.anemometer] mount = "body"), body axes FRD, m:
# onboard_ideal at the CoM with no downwash (the relative air velocity alone, the thesis's "ideal"
# on-board measurement taken literally: V_d - V_b); onboard_mast 0.5 m above the main rotor hub, its
# downwash from the actuator-disc field (k = 1 - 0.5 / sqrt(0.5^2 + R^2) = 0.49 of v_i) and its lever
# arm 0.76 m above the CoM (a pitch rate q adds 0.76 q m/s to its x reading).
ONBOARD_MAST_ABOVE_HUB_M = 0.5
# White noise per 4 Hz record sample of the rough-record variants, m/s rms: a characterisation, not a
# measurement (the thesis's roof record is not published); 0.3 and 1.0 were flown too (docs).
ROUGH_JITTER_M_S = 0.6


@dataclass(frozen=True)
class Variant:
    """One row of the sensitivity table: what is changed against the paper-a experiment."""

    key: str
    mechanism: str          # the candidate mechanism it tests
    change: str             # what was changed, in words
    weights: LqrWeights | None = None
    plant: tuple[tuple[str, float | tuple[float, ...]], ...] = ()   # dotted name, SI value
    wind: WindRecordSpec | None = None
    sensor: str = "young81000"          # one of SENSORS
    window: str = "strongest"           # or "record"
    ff_scale: float = 1.0
    ff_controls: tuple[str, ...] = CONTROLS
    ff_gain: tuple[tuple[str, float], ...] = ()    # (control, factor): u_ff of that control x factor
    wind_jitter_m_s: float = 0.0        # rms of the white noise added to each record sample
    metric: str = "truth"               # one of METRICS
    notes: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.sensor not in SENSORS:
            raise ValueError(f"Variant {self.key}: sensor {self.sensor!r}: allowed {', '.join(SENSORS)}")
        if self.metric not in METRICS:
            raise ValueError(f"Variant {self.key}: metric {self.metric!r}: allowed {', '.join(METRICS)}")
        for c, k in self.ff_gain:
            if c not in CONTROLS:
                raise ValueError(f"Variant {self.key}: ff_gain control {c!r}: allowed {', '.join(CONTROLS)}")
            if not (math.isfinite(k) and 0.0 <= k <= 2.0):
                raise ValueError(f"Variant {self.key}: ff_gain {c} factor {k!r}: allowed [0, 2]")
        if self.window not in ("strongest", "record"):
            raise ValueError(f"Variant {self.key}: window {self.window!r}: allowed strongest, record")
        bad = set(self.ff_controls) - set(CONTROLS)
        if bad:
            raise ValueError(f"Variant {self.key}: ff_controls {sorted(bad)}: allowed {', '.join(CONTROLS)}")
        if not (math.isfinite(self.wind_jitter_m_s) and 0.0 <= self.wind_jitter_m_s <= 3.0):
            raise ValueError(f"Variant {self.key}: wind_jitter_m_s {self.wind_jitter_m_s!r}: allowed [0, 3] m/s")
        if not (math.isfinite(self.ff_scale) and 0.0 <= self.ff_scale <= 2.0):
            raise ValueError(f"Variant {self.key}: ff_scale {self.ff_scale!r}: allowed [0, 2]")

    @property
    def redesigns_lqr(self) -> bool:
        return self.weights is not None or bool(self.plant)

    @property
    def edits_ff(self) -> bool:
        return self.ff_scale != 1.0 or self.ff_controls != CONTROLS or bool(self.ff_gain)

    @property
    def new_record(self) -> bool:
        return self.wind is not None or self.wind_jitter_m_s > 0.0

    @property
    def new_surrogate(self) -> bool:
        return bool(self.plant) or self.new_record or self.edits_ff

    def ff_factor(self, control: str) -> float:
        """What u_ff of ``control`` is multiplied by (ff_scale, ff_controls and ff_gain together)."""
        k = self.ff_scale if control in self.ff_controls else 0.0
        for c, g in self.ff_gain:
            if c == control:
                k *= g
        return k


def _flap_inertia(times: float) -> tuple[tuple[str, float], ...]:
    from sitl.airframe import load_airframe

    i0 = load_airframe(dsg.AIRFRAME).params.main_rotor.blade_flap_inertia
    return (("main_rotor.blade_flap_inertia", i0 * times),)


def variants() -> list[Variant]:
    """The declared rows, baseline first."""
    from sitl.airframe import load_airframe

    p = load_airframe(dsg.AIRFRAME).params
    tail_hub = p.tail_rotor.hub_position
    base_w = LqrWeights()
    tight = dataclasses.replace(base_w, position_m=0.2, velocity_m_s=0.5)
    return [
        Variant("baseline", "none", "the paper-a experiment, flown again through the variant path"),
        Variant("lqr_tight", "LQR weights", "Bryson 0.2 m, 0.5 m/s (position, velocity; rest as shipped)",
                weights=tight),
        Variant("lqr_soft", "LQR weights", "Bryson 2 m, 2 m/s, 0.2 rad (position, velocity, attitude)",
                weights=dataclasses.replace(base_w, position_m=2.0, velocity_m_s=2.0, attitude_rad=0.2)),
        Variant("lqr_costly_u", "LQR weights", "Bryson control 0.1 rad instead of 0.03 (less control effort)",
                weights=dataclasses.replace(base_w, control_rad=0.1)),
        Variant("lqr_cheap_u", "LQR weights", "Bryson control 0.01 rad instead of 0.03 (more control effort)",
                weights=dataclasses.replace(base_w, control_rad=0.01)),
        Variant("flap_slow", "flapping dynamics", "blade flap inertia x 3 (TPP tau_f 0.030 -> 0.090 s), "
                "LQR and surrogate redesigned on it", plant=_flap_inertia(3.0)),
        Variant("flybar_slow", "flapping dynamics", "flybar Lock number x 0.5 (tau_s 0.126 -> 0.25 s), "
                "redesigned", plant=(("flybar.lock_number", p.flybar.lock_number * 0.5),)),
        Variant("tail_low", "cross-coupling", "tail rotor hub at the CoM height (no roll moment from tail "
                "thrust), redesigned", plant=(("tail_rotor.hub_position", (tail_hub[0], tail_hub[1], 0.0)),)),
        Variant("ff_x_plane", "cross-coupling", "feedforward on collective and longitudinal only "
                "(lateral and tail u_ff zero)", ff_controls=("collective", "longitudinal")),
        Variant("record_seed14", "wind record", "another record of the same recipe (seed 14), surrogate "
                "retrained on it, its own strongest window", wind=WindRecordSpec(seed=dsg.WIND_SEED + 1)),
        Variant("window_record", "wind window", "metrics over the whole 200 s instead of the strongest 30 s",
                window="record"),
        Variant("windsonic_4hz", "wind measurement", "feedforward wind from a Gill WindSonic (2-D, 4 Hz, the "
                "thesis's sensor) on the mast instead of the 32 Hz R.M. Young", sensor="windsonic"),
        Variant("surrogate_x0.8", "surrogate accuracy", "u_ff x 0.8 (a surrogate error of 20 % of u_ff; "
                "Table 5.1 error reported)", ff_scale=0.8),
        Variant("estimate_metric", "measurement of v", "Imp from the autopilot's estimate (PoseFilter on the "
                "Vicon-like pose, 50 Hz ticks) instead of the simulator's truth", metric="estimate"),
        Variant("onboard_ideal", "wind measurement", "feedforward wind from an 81000 on board at the CoM, no "
                "downwash: it reads the wind less the helicopter's velocity", sensor="onboard_ideal"),
        Variant("onboard_mast", "wind measurement", f"81000 on board {ONBOARD_MAST_ABOVE_HUB_M:g} m above the "
                "hub: relative air, lever arm and downwash (0.49 v_i), uncorrected", sensor="onboard_mast"),
        Variant("ff_col_x0.5", "ff model error", "collective u_ff x 0.5 (a feedforward model with half the "
                "plant's translational lift)", ff_gain=(("collective", 0.5),)),
        Variant("ff_col_x1.5", "ff model error", "collective u_ff x 1.5 (translational lift 50 % stronger "
                "than the plant's)", ff_gain=(("collective", 1.5),)),
        Variant("governor_slow", "rotor speed", "governor loop wn 8 -> 2 rad/s (kp x 1/4, ki x 1/16), "
                "redesigned", plant=(("engine.governor_kp", p.engine.governor_kp / 4.0),
                                     ("engine.governor_ki", p.engine.governor_ki / 16.0))),
        Variant("record_rough", "wind record", f"record + {ROUGH_JITTER_M_S:g} m/s rms white noise per 4 Hz "
                "sample (roof turbulence the Dryden recipe lacks), surrogate retrained",
                wind_jitter_m_s=ROUGH_JITTER_M_S),
        # The mechanism that turns v_z (docs/experiments.md, "Paper A explained"): the WindSonic's 4 Hz
        # block average and hold put the feedforward ~0.23 s behind the plant's wind; above ~0.7 Hz a
        # feedforward that late adds more than it cancels. The late tail-rotor part shakes the yaw at
        # 1-3 Hz and the LQR answers yaw with collective, so v_z grows. It needs wind power there (the
        # rough record) and a loop whose own low-frequency v_z is small (the tighter LQR).
        Variant("windsonic_tight", "wind measurement", "WindSonic 4 Hz feedforward wind and the lqr_tight "
                "weights", sensor="windsonic", weights=tight),
        Variant("windsonic_rough", "wind measurement", "WindSonic 4 Hz feedforward wind on the record_rough "
                "record", sensor="windsonic", wind_jitter_m_s=ROUGH_JITTER_M_S),
        Variant("windsonic_rough_tight", "wind measurement", "WindSonic 4 Hz, the record_rough record and the "
                "lqr_tight weights together", sensor="windsonic", wind_jitter_m_s=ROUGH_JITTER_M_S,
                weights=tight),
    ]


# --------------------------------------------------------------------------- files of a variant

def scenario_text(v: Variant, wind_file: Path) -> str:
    """The paper-a scenario with the variant's record (absolute path), sensor and ``[plant]``."""
    import json

    from sitl.airframe import load_airframe

    text = SCENARIO_FILE.read_text()
    if text.count(SHIPPED_WIND_LINE) != 1 or text.count(YOUNG_BLOCK_START) != 1:
        raise ValueError(f"{SCENARIO_FILE}: expected one {SHIPPED_WIND_LINE!r} and one {YOUNG_BLOCK_START}: "
                         "the scenario changed, update windhover/experiments/paper_a_sensitivity.py")
    text = text.replace(SHIPPED_WIND_LINE, f"file = {json.dumps(str(Path(wind_file).resolve()))}")
    if v.sensor != "young81000":
        head, _, tail = text.partition(YOUNG_BLOCK_START)
        rest = tail.split("\n[", 1)
        text = head + sensor_block(v.sensor) + ("\n[" + rest[1] if len(rest) > 1 else "")
    if v.plant:
        params = load_airframe(dsg.AIRFRAME).params
        lines = ["", "[plant]  # paper-a sensitivity variant " + v.key]
        for name, value in v.plant:
            group, key = name.split(".")
            unit = {f.name: f for f in dataclasses.fields(getattr(params, group))}[key].metadata["unit"]
            val = list(value) if isinstance(value, tuple) else float(value)
            lines.append(f"{json.dumps(name)} = {{ value = {json.dumps(val)}, unit = {json.dumps(unit)}, "
                         f"source = {json.dumps('sensitivity variant ' + v.key)} }}")
        text = text.rstrip("\n") + "\n" + "\n".join(lines) + "\n"
    return text


def sensor_block(sensor: str) -> str:
    """The scenario's feedforward anemometer for ``sensor`` (one of :data:`SENSORS` but the shipped one)."""
    import json

    from sitl.airframe import load_airframe

    if sensor == "windsonic":
        return ("[sensors.windsonic]\nname = \"wind\"\nmount = \"mast\"\n"
                "rate_hz = { value = 4, unit = \"Hz\", source = \"thesis sec. 5.3: WindSonic outputs at 4 Hz\" }\n"
                "position_ned = { value = [0.0, 3.0, -20.0], unit = \"m\", "
                "source = \"as the 81000 of paper-a.toml\" }\nallow_jitter = true\n")
    head = ("[sensors.anemometer]\nname = \"wind\"\nmount = \"body\"\n"
            "rate_hz = { value = 32, unit = \"Hz\", source = \"as the 81000 of paper-a.toml\" }\n")
    if sensor == "onboard_ideal":
        return head + ("offset_b = { value = [0.0, 0.0, 0.0], unit = \"m\", source = \"sensitivity: at the CoM\" }\n"
                       "downwash_factor = { value = 0.0, unit = \"1\", source = \"sensitivity: no downwash\" }\n"
                       "allow_jitter = true\n")
    if sensor == "onboard_mast":
        mr = load_airframe(dsg.AIRFRAME).params.main_rotor
        hub = [float(c) for c in mr.hub_position]
        off = [hub[0], hub[1], hub[2] - ONBOARD_MAST_ABOVE_HUB_M]
        return head + (
            f"offset_b = {{ value = {json.dumps(off)}, unit = \"m\", source = \"sensitivity: a mast "
            f"{ONBOARD_MAST_ABOVE_HUB_M:g} m above the main rotor hub\" }}\n"
            f"hub_b = {{ value = {json.dumps(hub)}, unit = \"m\", source = \"bergen main_rotor.hub_position\" }}\n"
            f"rotor_radius = {{ value = {float(mr.radius)!r}, unit = \"m\", source = \"bergen main_rotor.radius\" }}\n"
            "allow_jitter = true\n")
    raise ValueError(f"sensor {sensor!r}: allowed {', '.join(SENSORS[1:])}")


JITTER_SEED = 5   # the seed of the wind_jitter_m_s noise (another seed: another record of the same kind)


def write_record(v: Variant, path: Path) -> Path:
    """The variant's record: its recipe's (or the shipped recipe's), plus ``wind_jitter_m_s`` white noise
    on each sample's speed (seeded, still >= 0 and at the WindSonic's 0.01 m/s resolution)."""
    import numpy as np

    spec = v.wind or WindRecordSpec()
    times, speeds = dsg.synthesize_wind_record(spec)
    if v.wind_jitter_m_s > 0.0:
        noise = np.random.default_rng(JITTER_SEED).normal(0.0, v.wind_jitter_m_s, len(speeds))
        speeds = [round(max(0.0, s + float(n)) / 0.01) * 0.01 for s, n in zip(speeds, noise)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dsg.wind_record_text(times, speeds))
    return path


def write_design(v: Variant, d: Path, wind_file: Path) -> dict[str, Any]:
    """The variant's design files in ``d`` (the shipped names); returns what the row reports about them."""
    import numpy as np

    from autopilot.control.lqr import load_design, save_design
    from autopilot.control.surrogate import Surrogate
    from sitl.airframe import load_airframe
    from windhover.experiments import paper_a as A

    d.mkdir(parents=True, exist_ok=True)
    model = load_airframe(dsg.AIRFRAME, overrides=dict(v.plant) if v.plant else None)
    notes: dict[str, Any] = {}
    lqr_out, sur_out = d / dsg.LQR_FILE.name, d / dsg.SURROGATE_FILE.name
    if v.redesigns_lqr:
        weights = v.weights or LqrWeights()
        lqr = dsg.design_lqr(model, dsg.CONTROL_RATE_HZ, weights)
        save_design(lqr, lqr_out, dsg.lqr_meta(model, weights))
    else:
        lqr = load_design(dsg.LQR_FILE)[0]
        lqr_out.write_text(dsg.LQR_FILE.read_text())
    notes["lqr_closed_loop_radius"] = lqr.closed_loop_radius
    if bool(v.plant) or v.new_record:
        winds = dsg.training_winds(dsg.control_tick_winds(wind_file), dsg.DEFAULT_POINTS)
        sur = dsg.fit_trim_surrogate(model, winds, source=f"sensitivity variant {v.key}").surrogate
    else:
        sur = Surrogate.load(dsg.SURROGATE_FILE)
    if v.edits_ff:
        w2, b2 = np.array(sur.w2), np.array(sur.b2)
        for j, c in enumerate(CONTROLS):
            # T(w) - T(0) is linear in the output layer's weights: scaling row j scales u_ff_j by k.
            w2[j] *= v.ff_factor(c)
        sur = dataclasses.replace(sur, w2=w2, b2=b2)
        err, n = A.surrogate_test_error(model, sur, wind_file)
        notes["surrogate_err_pct"] = err
        notes["surrogate_test_points"] = n
    sur.save(sur_out)
    return notes


# --------------------------------------------------------------------------- flying and measuring

def run_variant(v: Variant, out_dir: Path, seed: int = 0) -> dict[str, Any]:
    """Fly the variant's fb and ff cases (direct mode, the paper-a comparison) and measure its row."""
    from windhover import launch as L
    from windhover import stack_experiments as X
    from windhover.direct import DirectError, fly_spec

    out_dir.mkdir(parents=True, exist_ok=True)
    wind_file = dsg.WIND_CSV
    if v.new_record:
        wind_file = write_record(v, out_dir / "wind.csv")
    scen = out_dir / "scenario.toml"
    scen.write_text(scenario_text(v, wind_file))
    custom_design = v.redesigns_lqr or v.new_surrogate
    notes = write_design(v, out_dir / "design", wind_file) if custom_design else {}
    res = L.resolve_names(str(scen), "", None, None)
    base = L.headless_spec(res, "lockstep", seed, L.Ports(None, 0, 0), out_dir)
    ap_args = ("--design-dir", str((out_dir / "design").resolve())) if custom_design else ()
    dirs: dict[str, Path] = {}
    row: dict[str, Any] = {"key": v.key, "mechanism": v.mechanism, "change": v.change, **notes}
    for case, params in X.PAPER_A_COMPARE["ff"].items():
        spec = dataclasses.replace(base, run_dir=out_dir / case, params={**base.params, **params},
                                   autopilot_args=(*base.autopilot_args, *ap_args))
        try:
            fly_spec(spec, math.inf, quiet=True)
        except DirectError as exc:
            return {**row, "crashed": f"case {case}: {exc}"}
        dirs[case] = spec.run_dir
    if v.window == "record":
        # From the first physics step (the log has no row at t = 0) to the end of the 200 s.
        i0, i1 = 1, int(round(200.0 * 200.0))
    else:
        i0, i1, _, _ = X.paper_a_window(wind_file)
    if v.metric == "estimate":
        ser = {c: estimate_series(d, i0, i1) for c, d in dirs.items()}
    else:
        ser = {c: X.paper_a_series(d, i0, i1) for c, d in dirs.items()}
    row.update(X.paper_a_improvement(ser["fb"], ser["ff"]))
    row["window_s"] = [i0 * 0.005, (i1 - 1) * 0.005]
    return row


def estimate_series(flight_dir: Path, i0: int, i1: int) -> dict[str, list[float]]:
    """As :func:`windhover.stack_experiments.paper_a_series`, but the autopilot's own estimate (its PoseFilter
    on the Vicon-like pose, ``ticks.csv``) at the 50 Hz control ticks inside the 200 Hz window [i0, i1).

    The tick log holds the estimated position and NED velocity, not the attitude; the body velocity is
    turned by the simulator's true attitude at the tick (the Vicon's attitude noise, ~0.1 deg, moves a
    velocity of 0.1 m/s by 2e-4 m/s: negligible against the velocity estimate's own error)."""
    import numpy as np

    from sitl.log import load_run
    from windhover import stack_experiments as X
    from windhover.experiments import paper_a as A
    from windlink.frames import ned_to_body
    from windlink.tick_log import read_ticks

    ticks = [r for r in read_ticks(flight_dir / "autopilot" / "ticks.csv") if i0 * 5_000 <= r.t_us < i1 * 5_000]
    tr = load_run(flight_dir / "sitl")["truth"]
    t_us = tr["t_us"].astype(np.int64)
    want = np.array([r.t_us for r in ticks], dtype=np.int64)
    idx = np.searchsorted(t_us, want)
    if not ticks or idx[-1] >= len(t_us) or not np.array_equal(t_us[idx], want):
        raise X.StackExperimentError(f"{flight_dir}: the tick log and the run log do not cover the metric window "
                                     f"{i0 * 5e-3:g}-{i1 * 5e-3:g} s at common 50 Hz ticks")
    out: dict[str, list[float]] = {s: [] for s in A.STATES}
    ref = (0.0, 0.0, -A.HOVER_ALT_M)
    for r, i in zip(ticks, idx):
        q = (float(tr["q0"][i]), float(tr["q1"][i]), float(tr["q2"][i]), float(tr["q3"][i]))
        vb = ned_to_body(q, r.vel)
        for k in range(3):
            out[A.STATES[k]].append(r.pos[k] - ref[k])
            out[A.STATES[3 + k]].append(vb[k])
    return out


def run_variants(out_dir: str | Path, seed: int = 0, keys: list[str] | None = None,
                 progress: bool = True) -> list[dict[str, Any]]:
    """Every declared variant's row (or those of ``keys``), each flown into ``out_dir/KEY``."""
    from windlink.log_writer import status_line

    rows = []
    todo = [v for v in variants() if keys is None or v.key in keys]
    for i, v in enumerate(todo):
        if progress:
            status_line(f"paper-a sensitivity {i + 1}/{len(todo)}: {v.key}")
        rows.append(run_variant(v, Path(out_dir) / v.key, seed))
    return rows


def thesis_row() -> dict[str, Any]:
    from windhover.experiments import paper_a as A

    return {"key": "thesis", "mechanism": "-", "change": THESIS_SOURCE,
            "imp_pct": dict(A.THESIS["imp_pct"]), "p2p_change_pct": dict(A.THESIS["p2p_change_pct"])}


def table(rows: list[dict[str, Any]]) -> list[list[Any]]:
    """Header and one line per row: key, mechanism, Imp x/y/z/vx/vy/vz (%)."""
    out: list[list[Any]] = [["variant", "mechanism", *(f"Imp {s} %" for s in STATES)]]
    for r in [thesis_row(), *rows]:
        if "crashed" in r:
            out.append([r["key"], r["mechanism"], "crashed", *[""] * 5])
        else:
            out.append([r["key"], r["mechanism"], *(r["imp_pct"][s] for s in STATES)])
    return out


def report(rows: list[dict[str, Any]], experiment_imp: dict[str, float]) -> dict[str, Any]:
    """``metrics["sensitivity"]`` of the paper-a report: the rows, the thesis's, and the baseline check."""
    base = next((r for r in rows if r["key"] == "baseline"), None)
    return {"thesis": thesis_row(), "rows": rows, "source": THESIS_SOURCE,
            "baseline_equals_experiment": base is not None and base.get("imp_pct") == experiment_imp}


def markdown(sens: dict[str, Any]) -> str:
    """The sensitivity table as markdown (docs/experiments.md, generated from the stored results)."""
    lines = ["| variant | mechanism | what was changed | Imp x | Imp y | Imp z | Imp v_x | Imp v_y | Imp v_z |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in [sens["thesis"], *sens["rows"]]:
        if "crashed" in r:
            cells = ["crashed"] + [""] * 5
        else:
            cells = [f"{r['imp_pct'][s]:.0f}" for s in STATES]
        lines.append(f"| {r['key']} | {r['mechanism']} | {r['change']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python3 -m windhover.experiments.paper_a_sensitivity KEY ... [--out DIR] [--seed N]``: fly some
    variants (all without KEY) and print their rows as JSON (the stated table comes from the paper-a run)."""
    import argparse
    import json
    import sys
    import tempfile

    keys = [v.key for v in variants()]
    p = argparse.ArgumentParser(prog="python3 -m windhover.experiments.paper_a_sensitivity",
                                description="fly paper-a sensitivity variants (direct mode) and print their rows")
    p.add_argument("keys", nargs="*", metavar="KEY", help=f"variants (default all): {', '.join(keys)}")
    p.add_argument("--out", default=None, metavar="DIR", help="flight directories (default: a temporary one)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    args = p.parse_args(argv)
    bad = [k for k in args.keys if k not in keys]
    if bad:
        p.error(f"KEY {bad[0]!r}: not one of {', '.join(keys)}")
    with tempfile.TemporaryDirectory(prefix="paper-a-sensitivity-") as tmp:
        rows = run_variants(args.out or tmp, args.seed, args.keys or None)
    json.dump(rows, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
