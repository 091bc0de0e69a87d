"""Hidden truth: a vehicle changed from ALIV3 at random (seeded) flies the identification
scenario in the simulator; ``model identify`` on its recording must recover the changes, with
intervals that hold the truth, and its Bv rows must match the changed vehicle's own
linearisation (``model/linear.py``).  ``model validate`` must rate the identified file above
the nominal one on that flight, and ``mixer generate`` must accept the identified file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from tiltquad_px4.cli import main
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.vehicle import load_vehicle, vehicle_to_dict

#: relative tolerances of the acceptance criteria
TOLERANCE = {"KT": 0.03, "motor time constant": 0.10, "servo time constant": 0.10,
             "Ixx": 0.10, "Iyy": 0.10, "Izz": 0.15, "KQ": 0.15}


def changed_vehicle(seed: int, path: Path) -> dict[str, float]:
    """Write ALIV3 with random changes of KT, KQ, the inertia diagonal and the time constants
    (geometry, mass and motor gain kept) to ``path``; the true values by name."""
    rng = np.random.default_rng(seed)
    doc = vehicle_to_dict(load_vehicle("aliv3"))
    doc["name"] = f"aliv3-changed-{seed}"
    prop = next(iter(doc["propellers"].values()))
    prop["kt"] *= rng.uniform(0.85, 0.95)
    prop["kq"] *= rng.uniform(1.10, 1.30)
    doc["inertia"] = [doc["inertia"][0] * rng.uniform(1.15, 1.35),
                      doc["inertia"][1] * rng.uniform(0.90, 1.10),
                      doc["inertia"][2] * rng.uniform(0.80, 0.90)]
    motor = next(iter(doc["motors"].values()))
    motor["time_constant"] = rng.uniform(0.06, 0.09)
    tau_s = rng.uniform(0.11, 0.16)
    for servo in doc["servos"].values():
        servo["time_constant"] = tau_s
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return {"KT": prop["kt"], "KQ": prop["kq"], "Ixx": doc["inertia"][0],
            "Iyy": doc["inertia"][1], "Izz": doc["inertia"][2],
            "motor time constant": motor["time_constant"], "servo time constant": tau_s}


def fly_and_identify(tmp: Path, seed: int) -> tuple[dict, dict, Path, Path]:
    """Changed vehicle, its simulated identification flight and ``model identify`` on it:
    (truth, identification.json, changed vehicle file, identified vehicle file)."""
    tmp.mkdir(parents=True, exist_ok=True)
    truth_file = tmp / "changed.toml"
    truth = changed_vehicle(seed, truth_file)
    run = tmp / "run"
    assert main(["sim", "run", "identification", "--vehicle", str(truth_file), "--out",
                 str(run), "--no-plots", "--seed", str(seed)]) == 0
    out = tmp / "identified.toml"
    assert main(["model", "identify", str(run / "run.mcap"), "--vehicle", "aliv3", "--out",
                 str(out), "--report", str(tmp / "report")]) == 0
    report = json.loads((tmp / "report" / "identification.json").read_text())
    return truth, report, truth_file, out


def moment_rows_close(estimate: np.ndarray, true: np.ndarray, tol: float = 0.10,
                      small: float = 0.1) -> bool:
    """Every moment-row entry within ``tol`` of the true one; an entry below ``small`` of its
    row's largest is held to ``tol`` of that fraction of the row's largest."""
    floor = small * np.abs(true).max(axis=1, keepdims=True)
    return bool(np.all(np.abs(estimate - true) <= tol * np.maximum(np.abs(true), floor)))


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> tuple[dict, dict, Path, Path]:
    return fly_and_identify(tmp_path_factory.mktemp("truth"), seed=11)


@pytest.mark.timeout(900)
def test_identify_recovers_the_hidden_changes(flight) -> None:
    truth, report, truth_file, out = flight
    values = report["values"]
    for name, tol in TOLERANCE.items():
        est = values[name]["value"]
        assert abs(est / truth[name] - 1) <= tol, (name, est, truth[name])
    inside = [values[k]["lo"] <= truth[k] <= values[k]["hi"] for k in TOLERANCE]
    assert sum(inside) >= len(inside) - 1, list(zip(TOLERANCE, inside))
    # the identified file loads and carries a comment on every identified value
    text = out.read_text()
    assert load_vehicle(out).rotors[0].propeller.kt == pytest.approx(values["KT"]["value"])
    assert text.count("# identified:") >= 5 and "run.mcap" in text


@pytest.mark.timeout(900)
def test_identified_bv_matches_the_true_linearisation(flight) -> None:
    truth, report, truth_file, _ = flight
    true_bv = linearize(load_vehicle(truth_file)).Bv[:3]
    nominal_bv = linearize(load_vehicle("aliv3")).Bv[:3]
    est = np.array(report["bv"]["value"])[:3]
    assert moment_rows_close(est, true_bv), (est, true_bv)
    # model-free: a linear fit, so the products of simultaneous motor and servo excursions
    # leak into the small entries (the motors' yaw, from KQ): those within 2.5 % of the row
    est = np.array(report["bv_regression"]["value"])[:3]
    assert moment_rows_close(est, true_bv, small=0.25), (est, true_bv)
    # the changes are large enough that the nominal vehicle's rows fail the same check
    assert not moment_rows_close(nominal_bv, true_bv)


@pytest.mark.timeout(900)
def test_validate_rates_the_identified_file_above_the_nominal(flight, tmp_path) -> None:
    _, _, _, out = flight
    log = out.parent / "run" / "run.mcap"
    scores = {}
    for name, vehicle in (("nominal", "aliv3"), ("identified", str(out))):
        folder = tmp_path / name
        assert main(["model", "validate", str(log), "--vehicle", vehicle, "--out",
                     str(folder)]) == 0
        scores[name] = json.loads((folder / "validation.json").read_text())
        assert (folder / "rates.png").stat().st_size > 1000
    for axis in ("roll", "pitch", "yaw"):
        ident = scores["identified"]["vaf_percent"]["rates"][axis]
        nominal = scores["nominal"]["vaf_percent"]["rates"][axis]
        assert ident > 90.0 and ident > nominal, (axis, ident, nominal)
    err_i = scores["identified"]["prediction_error"]["0.5"]["rates"]
    err_n = scores["nominal"]["prediction_error"]["0.5"]["rates"]
    assert sum(err_i.values()) < 0.5 * sum(err_n.values())


@pytest.mark.timeout(900)
def test_mixer_generate_takes_the_identified_file(flight, tmp_path) -> None:
    _, _, _, out = flight
    assert main(["mixer", "generate", "--vehicle", str(out), "--out", str(tmp_path)]) == 0
    assert list(tmp_path.rglob("*.mix")) and list(tmp_path.rglob("*.params"))


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_intervals_hold_the_truth_over_ten_seeds(tmp_path) -> None:
    """Over ten changed vehicles every quantity is recovered within its tolerance, and the
    95 % intervals hold the truth in at least 90 % of the (quantity, seed) pairs and in at
    least 7 of 10 seeds for every quantity (measured: the servo time constant's and Ixx's
    intervals are the tightest, about 8 of 10)."""
    hits = {k: 0 for k in TOLERANCE}
    for seed in range(100, 110):
        truth, report, _, _ = fly_and_identify(tmp_path / str(seed), seed)
        for k in TOLERANCE:
            v = report["values"][k]
            assert abs(v["value"] / truth[k] - 1) <= TOLERANCE[k], (seed, k, v, truth[k])
            hits[k] += v["lo"] <= truth[k] <= v["hi"]
    assert sum(hits.values()) >= 0.9 * 10 * len(TOLERANCE), hits
    assert all(n >= 7 for n in hits.values()), hits
