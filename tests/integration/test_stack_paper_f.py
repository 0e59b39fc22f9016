"""paper-f (thesis sec. 10.4, Figs 10.3-10.5) as an experiment (windhover/stack_experiments.py): the shipped
scenario is the experiment's, the perturbed plant is the one the seed names, direct mode (``windhover experiment
run paper-f``) is the lockstep stack to the last bit, and the thesis's claims as they come out."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from support import assert_same_flight, headless_report, launch_headless, metrics_equal

pytestmark = [pytest.mark.timeout(300), pytest.mark.process]   # a fixture flies four 200 s stacks

CASES = ("adapt_off", "adapt_on", "pid")   # the cases with the 1 % / 2 % parity (docs/launch.md)
AXES = ("x", "y", "z")


@pytest.fixture(scope="module")
def paper_f(direct_runs):
    """The perturbed plant of PERTURBED_SEED (``--compare adapt``) in direct mode: the very flights of the
    lockstep stack (test_paper_f_direct_mode_is_the_lockstep_stack), so one direct run serves both."""
    return direct_runs.get("paper-f", "--seed", str(PERTURBED_SEED))


def test_paper_f_scenario_file_matches_the_experiment():
    """Airframe, length, hover point and the disturbance the simulator builds (closed form 10.12-10.13
    of paper_f's thesis_preset, from t = 0) equal the direct run's."""
    from sitl.scenario import load_scenario, resolve
    from sitl.wind import wind_from_config
    from sitl.wind.exosystem import thesis_preset
    from windhover.experiments import paper_f as F

    sc = load_scenario("paper-f")
    assert sc.header.airframe == F.AIRFRAME and sc.header.duration == F.T_END_S
    assert sc.initial.airborne and tuple(sc.initial.position_ned) == (0.0, 0.0, -F.HOVER_ALT_M)
    built = wind_from_config(sc.wind, resolve("paper-f"), np.random.default_rng(0))
    direct = thesis_preset(1.0)
    for t in (0.0, 0.013, 1.7, 63.0, 171.2, 199.99):
        assert built.force(t) == pytest.approx(direct.force(t), abs=1e-12), t
        assert built.velocity(t, (0.0, 0.0, -20.0)) == (0.0, 0.0, 0.0)
    assert max(abs(v) for v in direct.force(1.7)) > 1.0   # a real disturbance, not zeros
    vicon = sc.sensors["vicon"]
    assert all(vicon[k]["value"] == 0.0 for k in ("latency", "pos_noise", "att_noise"))


PERTURBED_SEED = 4   # holds in every case (mass +26.6 %); a heavy plant, as the light ones failed before the box design


@pytest.fixture(scope="module")
def paper_f_perturbed(tmp_path_factory, direct_runs):
    direct_runs.start("paper-f", "--seed", str(PERTURBED_SEED))   # flies beside the stack
    out = tmp_path_factory.mktemp("paper-f-perturbed")
    return out, headless_report(out, "paper-f", "--compare", "adapt", "--seed", str(PERTURBED_SEED), timeout=280)


@pytest.fixture(scope="module")
def paper_f_perturbed_direct(direct_runs):
    return direct_runs.get("paper-f", "--seed", str(PERTURBED_SEED))


@pytest.mark.slow
def test_paper_f_direct_mode_is_the_lockstep_stack(paper_f_perturbed, paper_f_perturbed_direct):
    """One control path, every case (``measured`` included) at seed 4: ``windhover experiment run paper-f``
    reports the metrics of ``windhover launch --headless --clock lockstep --compare adapt`` to the last bit,
    and every log of every case is the same byte for byte."""
    (s_out, s_rep), (d_out, d_rep) = paper_f_perturbed, paper_f_perturbed_direct
    metrics_equal(s_rep, d_rep)
    assert d_rep["metadata"]["compare"] == "adapt"
    for case in ("measured", *CASES):
        assert_same_flight(s_out / case, d_out / case)


@pytest.mark.slow
def test_paper_f_perturbed_plant_is_the_seed_s(paper_f_perturbed):
    """Figs 10.4-10.5 at seed 4: the simulator flies exactly ``paper_f.perturbed_model``'s plant (the very
    floats, named in the run log's meta), the autopilot the nominal model."""
    from sitl.log import load_run
    from windhover.experiments import paper_f as F

    out, rep = paper_f_perturbed
    m = rep["metrics"]
    want_rel = F.perturbation(PERTURBED_SEED)
    assert set(want_rel) == set(F.UNCERTAIN) and max(abs(r) for r in want_rel.values()) > 0.25
    nominal = F.load_airframe(F.AIRFRAME).params
    direct_plant = F.perturbed_model(F.load_airframe(F.AIRFRAME), want_rel).params
    for case in CASES:
        meta = load_run(out / case / "sitl").meta
        plant = meta["plant"]
        # Every uncertain parameter but those the airframe has at zero (simple's y_M: 0 x (1 + r) = 0).
        zero = {n for n in F.UNCERTAIN if getattr(getattr(nominal, n.split(".")[0]), n.split(".")[1]) == 0.0}
        assert zero == {"main_rotor.y_m"} and direct_plant.main_rotor.y_m == 0.0
        assert set(plant) == set(F.UNCERTAIN) - zero, case
        for name in plant:
            group, key = name.split(".")
            e = plant[name]
            assert e["nominal"] == getattr(getattr(nominal, group), key)
            assert e["value"] == getattr(getattr(direct_plant, group), key), (case, name)   # the same float
            assert f"seed={PERTURBED_SEED}" in e["source"]
        got = m[case]["perturbation"]
        assert set(got) == set(plant) and all(abs(got[k] - want_rel[k]) < 1e-12 for k in got), case
        # The simulator flew the per-case copy of paper-f with the [plant] table (the autopilot gets no scenario).
        info = json.loads((out / case / "launch.json").read_text())
        assert Path(info["scenario"]) == out / case / "scenario.toml", info["scenario"]
    # The thesis's claim survives the 30 % perturbation at this seed.
    for a in AXES:
        assert m["adapt_on"]["rms_last30_m"][a] < 0.5 * m["adapt_off"]["rms_last30_m"][a], a


@pytest.mark.slow
def test_paper_f_flights_answer_every_tick(paper_f):
    """Every case flies 200 s, one RC frame per 20 ms tick, none rejected, no failsafe; the main rotor never
    lifts less than zero nor all of the flown plant's weight at its weakest."""
    from windhover.experiments import paper_f as F

    _, rep = paper_f
    m = rep["metrics"]
    assert rep["experiment"] == "paper-f" and rep["metadata"]["stack"]["window_s"] == [170.0, 200.0]
    for case in CASES:
        s = m[case]
        assert s["diverged_at_s"] is None
        mass = F.load_airframe(F.AIRFRAME).params.body.mass * (1.0 + s["perturbation"].get("body.mass", 0.0))
        assert 0.0 < s["min_TM_N"] < mass * 9.80665
        st = rep["metadata"]["stack"]["cases"][case]
        assert st["rc_frames"] == 10_000 and st["rc_rejected"] == 0 and st["failsafe_entries"] == 0


@pytest.mark.slow
def test_paper_f_adaptation_helps_through_the_stack(paper_f):
    """The thesis's claim (Fig. 10.5 vs 10.4): with adaptation the position error of the last 30 s
    is a fraction of the error without, on every axis; the PID (no internal model of the sinusoids)
    does not reach the adaptive one either."""
    _, rep = paper_f
    m = rep["metrics"]
    for a in AXES:
        on, off, pid = (m[c]["rms_last30_m"][a] for c in ("adapt_on", "adapt_off", "pid"))
        assert on < 0.5 * off, (a, on, off)
        assert on < 0.5 * pid, (a, on, pid)
        assert m["adapt_on"]["max_last30_m"][a] < m["adapt_off"]["max_last30_m"][a]


@pytest.mark.slow
def test_paper_f_report_recomputed_from_the_raw_log(paper_f):
    """The force the simulator applied is the exosystem's closed form at each step's midpoint, and
    the RMS of y over the window recomputed by hand (sum of squares in Python floats) is the report's."""
    from sitl.log import load_run
    from sitl.wind.exosystem import thesis_preset

    out, rep = paper_f
    exo = thesis_preset(1.0)
    tr = load_run(out / "adapt_on" / "sitl")["truth"]
    t_us = tr["t_us"]
    for i in (0, 1, 777, 17_000, len(t_us) - 1):
        t_mid = (int(t_us[i]) - 5_000) * 1e-6   # a row is logged at the end of its 10 ms step
        want = exo.force(t_mid)
        got = (float(tr["force_n"][i]), float(tr["force_e"][i]), float(tr["force_d"][i]))
        assert got == pytest.approx(want, abs=1e-9), (i, got, want)
    ys = [float(pe) for tu, pe in zip(t_us, tr["pe"]) if int(tu) >= 170_000_000]
    assert len(ys) == 3001
    rms = math.sqrt(math.fsum(y * y for y in ys) / len(ys))
    assert math.isclose(rms, rep["metrics"]["adapt_on"]["rms_last30_m"]["y"], rel_tol=1e-9)


def test_compare_adapt_is_refused_where_there_is_no_such_experiment(tmp_path):
    r = launch_headless(tmp_path, "paper-a", "--compare", "adapt", timeout=220)
    assert r.returncode == 2
    assert "adapt" in r.stderr and "paper-f (--compare adapt, nominal)" in r.stderr


@pytest.mark.slow
def test_paper_f_measured_case_flies_on_the_force_instrument(paper_f):
    """Fig. 10.3: the force instrument's samples reach the controller at every tick and the plant is the
    nominal one."""
    from sitl.log import load_run
    from sitl.wind.exosystem import thesis_preset

    out, rep = paper_f
    s = rep["metrics"]["measured"]
    assert s["perturbation"] == {}
    ap = json.loads((out / "measured" / "autopilot" / "summary.json").read_text())
    assert ap["force_missing_ticks"] == 0 and ap["controller_faults"] == 0 and ap["late_samples"]["force"] == 0
    assert ap["controller"].startswith("internal-model")
    run = load_run(out / "measured" / "sitl")
    f = run["force"]
    exo = thesis_preset(1.0)
    assert len(f["t_us"]) == 10_000 and int(f["t_us"][0]) == 20_000 and int(f["t_us"][-1]) == 200_000_000
    for i in (0, 1, 4321, 9999):
        t = int(f["t_us"][i]) * 1e-6
        assert (float(f["fn"][i]), float(f["fe"][i]), float(f["fd"][i])) == exo.force(t)
    st = rep["metadata"]["stack"]["cases"]["measured"]
    assert st["rc_frames"] == 10_000 and st["rc_rejected"] == 0 and st["failsafe_entries"] == 0

    assert s["diverged_at_s"] is None and 0.0 < s["min_q0"] <= 1.0   # never overturned


@pytest.mark.slow
def test_paper_f_measured_is_the_best_case_horizontally(paper_f):
    """Thesis Fig. 10.3 vs 10.4-10.5: with the disturbance measured the horizontal error is the smallest of the
    four cases; vertically it beats adapt_off and the PID but not adapt_on (asserted as it is, so a change of
    either shows)."""
    _, rep = paper_f
    m = {c: rep["metrics"][c] for c in ("measured", *CASES)}
    for key in ("rms_last30_m", "max_last30_m"):
        for a in ("x", "y"):
            others = [m[c][key][a] for c in CASES]
            assert m["measured"][key][a] < 0.5 * min(others), (key, a)
        mz = m["measured"][key]["z"]
        assert mz < 0.5 * min(m["adapt_off"][key]["z"], m["pid"][key]["z"]), key
        assert m["adapt_on"][key]["z"] < mz, key


@pytest.mark.slow
def test_paper_f_measured_case_is_unperturbed_in_both_comparisons(paper_f, paper_f_perturbed):
    """``--compare adapt`` flies ``measured`` on the nominal plant (direct mode's Fig. 10.3 has no
    parameter uncertainty), as ``--compare nominal`` does: the same parameters in both comparisons, the
    airframe file's plant in the flight's log."""
    from sitl.log import load_run
    from windhover import stack_experiments as X

    assert X.PAPER_F_COMPARE["adapt"]["measured"] == X.PAPER_F_COMPARE["nominal"]["measured"] == {
        "CTL_FB": 2.0, "IM_MEASURED": 1.0, "IM_ATT_SCALE": 1.0}
    assert list(X.PAPER_F_COMPARE["adapt"]) == ["measured", "adapt_off", "adapt_on", "pid"]
    out_p, rep_p = paper_f_perturbed
    _, rep_n = paper_f
    assert load_run(out_p / "measured" / "sitl").meta["plant"] == {}
    a, b = rep_p["metrics"]["measured"], rep_n["metrics"]["measured"]
    assert a["rms_last30_m"] == b["rms_last30_m"] and a["max_last30_m"] == b["max_last30_m"]
    cases = [c for c, v in rep_p["metrics"].items() if isinstance(v, dict) and "rms_last30_m" in v]
    assert cases == ["measured", "adapt_off", "adapt_on", "pid"]
