"""A campaign catches a fragile design and names the parameter that drives the failures.

The batch engine on the built-in campaign's spreads (wind and gusts included), samples of
attitude-steps (thesis fig. 4.1), judged on the control-design criteria: the thesis' settling
and rise targets and actuator saturation. (The built-in campaign's box criterion also catches
the shipped LQR's lack of integral action on altitude: a vehicle heavier than its file hovers
low, for every weight set alike; it is left out here, where the weights are compared.)
"""

from __future__ import annotations

import dataclasses

import pytest

from tiltquad_px4.campaign import load_campaign
from tiltquad_px4.campaign.analysis import by_sample, pass_rate, sensitivity
from tiltquad_px4.campaign.engine import EngineSpec, run_chunk
from tiltquad_px4.model.vehicle import load_vehicle, vehicle_to_dict

pytestmark = pytest.mark.slow


def _campaign(**changes):
    c = load_campaign("aliv3-robustness")
    design = dataclasses.replace(c.criteria_for("attitude-steps"), box_margin_m=None)
    return dataclasses.replace(c, scenarios=("attitude-steps",),
                               criteria={"attitude-steps": design}, **changes)


def _fly(campaign, n: int) -> list[dict]:
    spec = EngineSpec(campaign, "batch", vehicle_to_dict(load_vehicle("aliv3")))
    return by_sample(run_chunk(spec, list(range(n))))


@pytest.mark.timeout(600)
def test_the_thesis_untuned_weights_pass_clearly_less_often_than_the_shipped_ones():
    shipped = pass_rate(_fly(_campaign(), 32))
    untuned = pass_rate(_fly(_campaign(weights="thesis-estimators"), 32))   # eq. 4.5.1
    assert shipped.rate >= 0.75, shipped
    assert untuned.rate <= 0.25, untuned
    assert untuned.high < shipped.rate       # outside the untuned rate's own interval


@pytest.mark.timeout(900)
def test_a_widened_motor_lag_causes_failures_and_tops_the_ranking():
    base = _campaign()
    wide = tuple(dataclasses.replace(p, spread=0.8) if p.key == "motors.*.time_constant" else p
                 for p in base.parameters)              # +-80 %, the rest as a real build
    samples = _fly(dataclasses.replace(base, parameters=wide), 48)
    assert pass_rate(samples).rate < 1.0                # failures appear
    ranking = sensitivity(samples)
    assert ranking[0].parameter == "motors.*.time_constant", ranking
    assert ranking[0].rho_margin > 0.5      # slower motors, worse margins (chance: |rho| < 0.3)
    assert abs(ranking[1].rho_margin) < ranking[0].rho_margin
