"""Paper A explained: the sensitivity table's declarations, its files, and its baseline row."""

from __future__ import annotations

import json

import pytest

from autopilot.flight_control import FlightControl
from autopilot.params import ParamTable
from autopilot.vehicle import AirframeFileError, load_airframe_info
from sitl.scenario import load_scenario
from windhover import design as dsg
from windhover.experiments import paper_a_sensitivity as S
from windhover.experiments import thesis_results


def test_variants_cover_the_candidates_with_three_lqr_weight_sets():
    vs = S.variants()
    assert vs[0].key == "baseline" and len({v.key for v in vs}) == len(vs)
    weights = {v.weights for v in vs if v.weights is not None}
    assert len(weights) >= 3 and dsg.LqrWeights() not in weights
    mechanisms = {v.mechanism for v in vs}
    assert {"LQR weights", "flapping dynamics", "cross-coupling", "wind record", "wind window",
            "wind measurement", "surrogate accuracy"} <= mechanisms


def test_stored_baseline_row_equals_the_experiments_own_numbers():
    """The baseline variant is flown again through the variant path (scenario copy, same design): its
    Table 5.2 row equals the paper-a experiment's of the same run, to the last bit."""
    m = thesis_results.load()["paper-a"]["metrics"]
    sens = m["sensitivity"]
    base = next(r for r in sens["rows"] if r["key"] == "baseline")
    assert base["imp_pct"] == m["imp_pct"] and base["p2p_change_pct"] == m["p2p_change_pct"]
    assert sens["baseline_equals_experiment"] is True
    assert sens["thesis"]["imp_pct"] == {"x": 17.0, "y": 1.0, "z": 32.0, "vx": 15.0, "vy": -3.0, "vz": -25.0}
    assert {r["key"] for r in sens["rows"]} == {v.key for v in S.variants()}


def test_variant_scenarios_parse_with_their_sensor_and_plant(tmp_path):
    by = {v.key: v for v in S.variants()}
    for key in ("baseline", "windsonic_4hz", "tail_low"):
        f = tmp_path / f"{key}.toml"
        f.write_text(S.scenario_text(by[key], dsg.WIND_CSV))
        sc = load_scenario(str(f))
        text = f.read_text()
        assert str(dsg.WIND_CSV.resolve()) in text and S.SHIPPED_WIND_LINE not in text
        assert ("[sensors.windsonic]" in text) == (key == "windsonic_4hz")
        assert ("[sensors.anemometer]" in text) == (key != "windsonic_4hz")
        assert set(sc.plant) == ({"tail_rotor.hub_position"} if key == "tail_low" else set())


def test_a_scaled_surrogate_scales_the_feedforward(tmp_path):
    """ff_scale / ff_controls edit the output layer: u_ff = T(w) - T(0) scales (or vanishes) per control,
    and the autopilot flies the files of --design-dir."""
    v = S.Variant("t", "surrogate accuracy", "test", ff_scale=0.5, ff_controls=("collective", "tail"),
                  ff_gain=(("tail", 1.5),))
    assert [v.ff_factor(c) for c in S.CONTROLS] == [0.5, 0.0, 0.0, 0.75]
    d = tmp_path / "design"
    notes = S.write_design(v, d, dsg.WIND_CSV)
    assert notes["surrogate_err_pct"]["collective"] > 0.01   # far above the shipped 4e-7 %
    info = load_airframe_info("bergen")
    shipped = FlightControl(info, ParamTable()).ad
    variant = FlightControl(info, ParamTable(), design_dir=d).ad
    for w in (-4.0, -8.0):
        a, b = shipped.ff([w]), variant.ff([w])  # type: ignore[attr-defined]
        assert b[0] == pytest.approx(0.5 * a[0], rel=1e-9) and b[3] == pytest.approx(0.75 * a[3], rel=1e-9)
        assert abs(a[1]) > 0.0 and b[1] == 0.0 and b[2] == 0.0
    with pytest.raises(AirframeFileError, match="only bergen"):
        FlightControl(load_airframe_info("corona"), ParamTable(), design_dir=d)


def test_onboard_variants_read_the_air_relative_to_the_helicopter(tmp_path):
    """The on-board variants' scenario builds an anemometer that reads what the variant says: at the CoM
    without downwash exactly R^T (w - v); on the mast above the hub also - omega x r and k v_i along the
    shaft, k the actuator disc's value 0.5 m above it (computed here from its closed form)."""
    import math

    import numpy as np

    from sitl.airframe import load_airframe
    from sitl.simulation import build_sensors
    from windlink.frames import quat_from_euler

    mr = load_airframe(dsg.AIRFRAME).params.main_rotor
    q = quat_from_euler(0.05, -0.09, 0.3)
    v, omega, wind, vi = (1.0, -0.5, 0.3), (0.2, 0.3, -0.1), (-7.0, 0.4, 0.0), 2.5
    x = [0.0, 0.0, -20.0, *v, *q, *omega]
    w0, w1, w2, w3 = q   # R (body to NED) from the quaternion, written out
    rot = np.array([[1 - 2 * (w2 * w2 + w3 * w3), 2 * (w1 * w2 - w0 * w3), 2 * (w1 * w3 + w0 * w2)],
                    [2 * (w1 * w2 + w0 * w3), 1 - 2 * (w1 * w1 + w3 * w3), 2 * (w2 * w3 - w0 * w1)],
                    [2 * (w1 * w3 - w0 * w2), 2 * (w2 * w3 + w0 * w1), 1 - 2 * (w1 * w1 + w2 * w2)]])
    rel = rot.T @ (np.array(wind) - np.array(v))
    r = np.array(mr.hub_position) - np.array([0.0, 0.0, S.ONBOARD_MAST_ABOVE_HUB_M])
    k = 1.0 - S.ONBOARD_MAST_ABOVE_HUB_M / math.hypot(S.ONBOARD_MAST_ABOVE_HUB_M, mr.radius)
    expected = {"onboard_ideal": rel,
                "onboard_mast": rel - np.cross(omega, r) + np.array([0.0, 0.0, k * vi])}
    by = {v.key: v for v in S.variants()}
    for key, want in expected.items():
        f = tmp_path / f"{key}.toml"
        f.write_text(S.scenario_text(by[key], dsg.WIND_CSV))
        _, anemos = build_sensors(load_scenario(str(f)).sensors, f, 200.0, np.random.default_rng(0))
        (name, a), = anemos
        assert name == "wind" and a.frame == "body"
        got = a.relative_air_velocity(x, lambda p: wind, vi)
        assert np.allclose(got, want, atol=1e-12), (key, got, want)


def test_rough_record_is_the_recipe_plus_the_stated_noise(tmp_path):
    """record_rough's record: the recipe's times, its speeds plus white noise of ROUGH_JITTER_M_S rms (within
    4 standard errors of 801 samples), zero mean, at the WindSonic's 0.01 m/s; the surrogate is retrained."""
    import numpy as np

    from sitl.wind.replay import read_wind_csv

    v = next(v for v in S.variants() if v.key == "record_rough")
    assert v.wind_jitter_m_s == S.ROUGH_JITTER_M_S > 0.0 and v.new_surrogate and v.sensor == "young81000"
    t_new, vel_new = read_wind_csv(S.write_record(v, tmp_path / "wind.csv"))
    t_old, vel_old = read_wind_csv(dsg.WIND_CSV)
    assert np.array_equal(t_new, t_old)
    d = -np.asarray(vel_new)[:, 0] + np.asarray(vel_old)[:, 0]
    n = d.size
    assert abs(float(np.sqrt(np.mean(d * d))) / S.ROUGH_JITTER_M_S - 1.0) < 4.0 / np.sqrt(2 * n)
    assert abs(float(d.mean())) < 4.0 * S.ROUGH_JITTER_M_S / np.sqrt(n)
    assert np.allclose(np.round(np.asarray(vel_new)[:, 0] * 100), np.asarray(vel_new)[:, 0] * 100, atol=1e-6)


def test_markdown_has_the_thesis_row_first():
    sens = thesis_results.load()["paper-a"]["metrics"]["sensitivity"]
    lines = S.markdown(sens).splitlines()
    assert lines[2].startswith("| thesis |") and " -3 | -25 |" in lines[2]
    assert len(lines) == 3 + len(sens["rows"])


@pytest.mark.slow
@pytest.mark.process
def test_stored_results_are_the_current_experiment(direct_runs):
    """The stored paper-a numbers (the docs' tables) are today's: the session's direct run of paper-a
    (seed 0) reports the same Table 5.2 row, to the last bit."""
    out, _ = direct_runs.get("paper-a")
    report = json.loads((out / "report.json").read_text())
    stored = thesis_results.load()["paper-a"]["metrics"]
    assert report["metrics"]["imp_pct"] == stored["imp_pct"]
    assert [r["verdict"] for r in report["comparison"]] == [
        r["verdict"] for r in thesis_results.T.comparison("paper-a", stored, "ff")]


@pytest.mark.slow
@pytest.mark.process
def test_estimate_metric_reads_the_autopilots_estimate(direct_runs):
    """estimate_metric's series are the autopilot's own estimate at its 50 Hz ticks: one per tick of the
    30 s window, close to the simulator's truth at the same instants but not equal to it (the PoseFilter
    on the noisy, late Vicon pose). Bounds are a characterisation of this run (measured: 1 mm, 0.011 m/s)."""
    import numpy as np

    from windhover import stack_experiments as X

    out, _ = direct_runs.get("paper-a")
    i0, i1, _, _ = X.paper_a_window()
    est = S.estimate_series(out / "fb", i0, i1)
    truth = X.paper_a_series(out / "fb", i0, i1)
    on_tick = [k for k in range(i1 - i0) if (i0 + k) % 4 == 0]   # 200 Hz samples at the 50 Hz ticks
    assert len(est["x"]) == len(on_tick) == 1500
    for s in S.STATES:
        err = float(np.sqrt(np.mean((np.asarray(est[s]) - np.asarray(truth[s])[on_tick]) ** 2)))
        if s in ("x", "y", "z"):
            assert err < 0.005, (s, err)
        else:
            assert 0.001 < err < 0.05, (s, err)
