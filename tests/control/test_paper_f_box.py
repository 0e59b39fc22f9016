"""The paper-f design against the +-30 % box: the necessary tilt condition as a computation (not an
outcome; the campaigns are in docs/experiments.md, paper-f, "Robustness over the +-30 % box")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.internal_model import ImGains, desired_attitude
from sitl.wind.exosystem import thesis_preset
from windhover.experiments import paper_f as pf


def test_required_q_d_is_the_half_angle_of_the_tilt_that_cancels_the_wind():
    # Independently: q_d of the fixed-point law (desired_attitude) for the true force and thrust.
    wind = thesis_preset(1.0)
    r = 0.8
    mg = r * 9.8 * 9.80665
    worst = max(math.hypot(*desired_attitude(*wind.force(t)[:2], 0.0, 0.0, mg + wind.force(t)[2], 0.0,
                                             1.0, 0.0, 0.0, 0.0)[:2])
                for t in np.arange(0.0, pf.T_END_S + 1e-9, 0.01))
    assert pf.required_q_d(r) == pytest.approx(worst, rel=1e-9)


def test_the_box_design_meets_the_tilt_condition_the_pre_box_one_did_not():
    need = {r: pf.required_q_d(r) for r in (0.7, 0.85, 1.0, 1.3)}
    assert need[0.7] > need[0.85] > need[1.0] > need[1.3]            # lighter needs more tilt
    g = ImGains()
    # The internal-model path holds the equilibrium of the lightest vertex (56 deg) unclipped...
    assert g.qd_max >= need[0.7]
    # ... and the reference stays inside Prop. 5's region 2 ||q||^2 < c, where (10.15) compensates tilt.
    assert g.qr_max is not None and 2.0 * g.qr_max ** 2 < g.c_sat
    # qr_max is below the lightest vertex's peak: there the reference is short by this much tilt (deg).
    short = 2.0 * (math.degrees(math.asin(need[0.7])) - math.degrees(math.asin(g.qr_max)))
    assert 0.0 < short < 3.0
    # The pre-box qd_max 0.35 clipped q_d at the equilibrium of every plant lighter than ~0.98 M_0.
    assert pf.required_q_d(0.98) > 0.35 > pf.required_q_d(1.0)


def test_required_q_d_refuses_a_lifted_plant():
    with pytest.raises(ValueError, match="mass_ratio"):
        pf.required_q_d(0.2)   # d_z up to 28.6 N lifts a 19 N plant
    with pytest.raises(ValueError, match="mass_ratio"):
        pf.required_q_d(-1.0)
