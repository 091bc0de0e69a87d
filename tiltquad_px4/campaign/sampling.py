"""The samples of a campaign: per-sample seeded draws applied to the vehicle file.

Sample ``i`` of a campaign with seed ``s`` draws its parameters from
``numpy.random.default_rng(SeedSequence([s, i]))`` and flies with the sensor seed of the same
sequence, so a sample is the same wherever and in whichever chunk it runs. A drawn vehicle is
the vehicle TOML document with the drawn values put in; it is written beside the results for
the worst samples and replays with ``sim run --vehicle``.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from typing import Any

import numpy as np

from tiltquad_px4.campaign.spec import Campaign, Parameter
from tiltquad_px4.errors import UserError

__all__ = ["NOISE_KEYS", "Sample", "apply_draws", "draw_samples", "matching_keys",
           "scale_sensor_noise"]

#: the sensor-noise keys of the vehicle file a noise scale multiplies (section 2.6)
NOISE_KEYS = ("sensors.accelerometer.noise_density", "sensors.gyroscope.noise_density",
              "sensors.magnetometer.noise_rms", "sensors.barometer.noise_rms",
              "sensors.gps.position_noise", "sensors.gps.velocity_noise")


@dataclass(frozen=True)
class Sample:
    """One sample: its index, sensor seed, drawn values (``key -> value``, a vector key by its
    first entry) and the draws themselves (``key -> factor`` or ``offset``)."""

    index: int
    seed: int
    values: dict[str, float]
    draws: dict[str, float]


def _leaves(doc: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted key -> value of every number or list of numbers in a TOML document."""
    out: dict[str, Any] = {}
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.update(_leaves(v, f"{prefix}{k}."))
    elif isinstance(doc, (int, float, list)) and not isinstance(doc, bool):
        if not isinstance(doc, list) or all(isinstance(x, (int, float)) for x in doc):
            out[prefix[:-1]] = doc
    return out


def matching_keys(doc: dict[str, Any], pattern: str) -> list[str]:
    """The numeric keys of the vehicle document ``doc`` a parameter key names (``*``: any)."""
    return [k for k in _leaves(doc) if fnmatch.fnmatchcase(k, pattern)
            and k.count(".") == pattern.count(".")]


def _nominal(doc: dict[str, Any], campaign: Campaign, key: str) -> float:
    """The nominal value a draw is relative to (a vector's first entry for display only)."""
    if key == "noise_scale":
        return 1.0
    if key.startswith("wind."):
        return float(campaign.wind.as_dict()[key[5:]])
    keys = matching_keys(doc, key)
    if not keys:
        raise UserError(f"{campaign.source}: parameter key {key!r}: no such number in the "
                        f"vehicle file of {campaign.vehicle}")
    v = _leaves(doc)[keys[0]]
    return float(v[0] if isinstance(v, list) else v)


def _draw(p: Parameter, rng: np.random.Generator) -> float:
    """The factor (relative) or offset (absolute) of one draw."""
    if p.distribution == "uniform":
        d = float(rng.uniform(-p.spread, p.spread))
    else:
        z = float(rng.standard_normal())
        z = max(-p.clip, min(p.clip, z))
        if p.distribution == "log-normal":
            return float(np.exp(p.sigma * z))
        d = p.sigma * z
    return 1.0 + d if p.relative else d


def draw_samples(campaign: Campaign, doc: dict[str, Any], indices: range | list[int]
                 ) -> list[Sample]:
    """The samples ``indices`` of ``campaign``; values as multipliers or offsets are resolved
    against the nominal vehicle document ``doc`` (relative: nominal x factor)."""
    nominal = {p.key: _nominal(doc, campaign, p.key) for p in campaign.parameters}
    out = []
    for i in indices:
        ss = np.random.SeedSequence([campaign.seed, int(i)])
        rng = np.random.default_rng(ss)
        draws = {p.key: _draw(p, rng) for p in campaign.parameters}
        values = {p.key: nominal[p.key] * draws[p.key] if p.relative
                  else nominal[p.key] + draws[p.key] for p in campaign.parameters}
        out.append(Sample(int(i), int(ss.generate_state(1)[0]), values, draws))
    return out


def scale_sensor_noise(doc: dict[str, Any], scale: float) -> None:
    """Multiply every sensor noise of the vehicle document ``doc`` by ``scale`` (in place)."""
    for key in NOISE_KEYS:
        _set(doc, key, lambda v: [x * scale for x in v] if isinstance(v, list) else v * scale)


def _set(doc: dict[str, Any], key: str, change: Any) -> None:
    *path, last = key.split(".")
    t = doc
    for k in path:
        t = t[k]
    t[last] = change(t[last])


def apply_draws(doc: dict[str, Any], campaign: Campaign, sample: Sample) -> dict[str, Any]:
    """The vehicle document of ``sample``: ``doc`` (unchanged) with the drawn values put in;
    a vector entry (inertia, noise per axis) is scaled (relative) or shifted (absolute) as
    a whole. The noise scale and the wind are not vehicle keys and are left out."""
    import copy

    out = copy.deepcopy(doc)
    for p in campaign.parameters:
        if p.key == "noise_scale" or p.key.startswith("wind."):
            continue
        d = sample.draws[p.key]
        if p.relative:
            def change(x: Any, f: float = d) -> Any:
                return [e * f for e in x] if isinstance(x, list) else x * f
        else:
            def change(x: Any, f: float = d) -> Any:
                return [e + f for e in x] if isinstance(x, list) else x + f
        for key in matching_keys(doc, p.key):
            _set(out, key, change)
    return out
