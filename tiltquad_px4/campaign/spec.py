"""Campaign TOML files into a validated :class:`Campaign` (format: docs/formats/campaign.md).

Read like the vehicle file: every error names the file, the key and the problem, unknown keys
included. A parameter's key is a dotted path into the vehicle TOML (``mass``,
``servos.*.time_constant``: ``*`` matches every table at that level and one draw applies to
all of them), ``noise_scale`` (the factor on every sensor noise of the vehicle) or a key of the
``[wind]`` table (``wind.gust_amplitude``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from tiltquad_px4.errors import UserError
from tiltquad_px4.gnc.control import WEIGHT_SETS
from tiltquad_px4.model.vehicle import TableReader as _Table

__all__ = ["BUILTIN_CAMPAIGNS", "Campaign", "Criteria", "DISTRIBUTIONS", "ENGINES",
           "GUST_SHAPES", "load_campaign", "MAX_SAMPLES", "Parameter", "parse_campaign",
           "RISE_TARGETS_S", "SETTLE_TARGETS_S", "Wind"]

DISTRIBUTIONS = ("normal", "uniform", "log-normal")
ENGINES = ("sequential", "batch")
GUST_SHAPES = ("none", "1-cosine", "dryden")
MAX_SAMPLES = 1_000_000
#: thesis section 4.3: rise-time targets of a step response, s (x, y: 5 s)
RISE_TARGETS_S = {"roll": 1.0, "pitch": 1.0, "yaw": 3.0, "z": 3.0, "x": 5.0, "y": 5.0}
#: thesis section 4.3: settling-time targets of a step response, s
SETTLE_TARGETS_S = {"roll": 3.0, "pitch": 3.0, "yaw": 10.0, "z": 10.0, "x": 10.0, "y": 10.0}
#: built-in campaigns: package data in tiltquad_px4/campaign/
BUILTIN_CAMPAIGNS = ("aliv3-robustness",)


@dataclass(frozen=True)
class Parameter:
    """One uncertain quantity: its key, distribution and spread.

    ``relative``: the draw multiplies the nominal value (``spread``/``sigma`` are fractions;
    log-normal: ``sigma`` of the factor's logarithm); else it is added to it (the key's unit).
    Normal and log-normal draws are clipped at ``clip`` standard deviations (a draw beyond
    is set to the bound).
    """

    key: str
    distribution: str
    relative: bool = True
    spread: float = 0.0     #: uniform: half-width
    sigma: float = 0.0      #: normal, log-normal: standard deviation
    clip: float = 3.0

    @property
    def column(self) -> str:
        """Its column in results.parquet: ``param.<key>``."""
        return f"param.{self.key}"


@dataclass(frozen=True)
class Wind:
    """The nominal disturbance: steady wind and gusts (carried to the wind model)."""

    steady_speed: float = 0.0       #: m/s, horizontal
    direction_deg: float = 0.0      #: where the wind comes from, deg from north
    gust: str = "none"              #: none, 1-cosine or dryden
    gust_amplitude: float = 0.0     #: m/s (1-cosine peak; Dryden: turbulence intensity)
    gust_length: float = 20.0       #: m (1-cosine gust length; Dryden: scale length)
    gust_start: float = 2.0         #: s, start of the 1-cosine gust

    def as_dict(self) -> dict[str, Any]:
        """The fields by name."""
        return dict(vars(self))


@dataclass(frozen=True)
class Criteria:
    """Pass criteria of one scenario; None switches a criterion off (defaults: thesis 4.3)."""

    settle: bool = True                       #: settling times within SETTLE_TARGETS_S
    rise: bool = True                         #: rise times within RISE_TARGETS_S
    max_tilt_deg: float | None = None         #: core tilt beyond the reference, deg
    saturation_max_s: float | None = 0.5      #: longest run of an actuator at a limit, s
    box_margin_m: tuple[float, float, float] | None = (0.5, 0.5, 0.3)  #: around the refs

    def names(self) -> list[str]:
        """The criteria switched on."""
        out = [n for n in ("settle", "rise") if getattr(self, n)]
        return out + [n for n in ("max_tilt_deg", "saturation_max_s", "box_margin_m")
                      if getattr(self, n) is not None]


#: defaults per built-in scenario: a translation keeps the core level (the tilt-rotor's point)
DEFAULT_CRITERIA = {"position-steps": Criteria(max_tilt_deg=5.0)}


@dataclass(frozen=True)
class Campaign:
    """A validated campaign description."""

    name: str
    source: str
    description: str = ""
    vehicle: str = "aliv3"
    scenarios: tuple[str, ...] = ("attitude-steps",)
    samples: int = 100
    seed: int = 0
    chunk: int = 8                            #: samples per task (Dask) and results part
    weights: str = "tuned"                    #: [controller] weights (gnc.control.WEIGHT_SETS)
    parameters: tuple[Parameter, ...] = ()
    wind: Wind = field(default_factory=Wind)
    criteria: dict[str, Criteria] = field(default_factory=dict)

    def criteria_for(self, scenario: str) -> Criteria:
        """The scenario's criteria (its own table, else the built-in defaults)."""
        return self.criteria.get(scenario, DEFAULT_CRITERIA.get(scenario, Criteria()))


def _int(r: _Table, name: str, lo: int, hi: int) -> int:
    v = r.raw(name)
    if isinstance(v, bool) or not isinstance(v, int):
        r.fail(r.key(name), f"must be an integer, got {v!r}")
    if not lo <= v <= hi:
        r.fail(r.key(name), f"must be in {lo}..{hi}, got {v}")
    return int(v)


def _optional(r: _Table, name: str, read: Any, default: Any) -> Any:
    return read(name) if name in r.table else default


def _read_parameter(r: _Table, wind_keys: set[str]) -> Parameter:
    key = r.string("key")
    if key.startswith("wind.") and key[5:] not in wind_keys:
        r.fail(r.key("key"), f"{key!r}: no such [wind] key ({', '.join(sorted(wind_keys))})")
    dist = r.choice("distribution", DISTRIBUTIONS)
    mode = _optional(r, "mode", lambda n: r.choice(n, ("relative", "absolute")), "relative")
    relative = mode == "relative"
    spread = sigma = 0.0
    if dist == "uniform":
        spread = r.number("spread", nonneg=True)
        if relative and spread >= 1.0:
            r.fail(r.key("spread"), f"a relative spread must be < 1, got {spread:g}")
    else:
        sigma = r.number("sigma", nonneg=True)
    clip = _optional(r, "clip", lambda n: r.number(n, positive=True), 3.0)
    if dist == "log-normal" and not relative:
        r.fail(r.key("mode"), "a log-normal draw is relative (a factor)")
    if dist == "normal" and relative and sigma * clip >= 1.0:
        r.fail(r.key("sigma"), f"sigma * clip = {sigma * clip:g} must be < 1 (the factor "
                               "would reach 0)")
    r.done()
    return Parameter(key, dist, relative, spread, sigma, clip)


def _read_wind(r: _Table) -> Wind:
    base = Wind()
    vals: dict[str, Any] = {}
    for k, v in base.as_dict().items():
        if k in r.table:
            vals[k] = (r.choice(k, GUST_SHAPES) if isinstance(v, str)
                       else r.number(k, nonneg=k != "direction_deg"))
    r.done()
    return Wind(**{**base.as_dict(), **vals})


def _read_criteria(r: _Table) -> Criteria:
    base = Criteria()
    vals: dict[str, Any] = {}
    for k in ("settle", "rise"):
        if k in r.table:
            v = r.raw(k)
            if not isinstance(v, bool):
                r.fail(r.key(k), f"must be true or false, got {v!r}")
            vals[k] = v
    for k in ("max_tilt_deg", "saturation_max_s"):
        if k in r.table:
            vals[k] = r.number(k, positive=True)
    if "box_margin_m" in r.table:
        vals["box_margin_m"] = r.vector("box_margin_m", nonneg=True)
    r.done()
    return Criteria(**{**vars(base), **vals})


def _scenario_path(r: _Table, s: str, builtin: Any) -> str:
    """A built-in scenario name, or a scenario file as an absolute path (a relative one is
    found beside the campaign file), so that workers elsewhere find it too."""
    if s in builtin:
        return s
    if not s.endswith(".toml"):
        r.fail("scenarios", f"{s!r} is neither a built-in scenario ({', '.join(builtin)}) "
                            "nor a .toml file")
    path = Path(s) if Path(s).is_absolute() else Path(r.source).parent / s
    if not path.is_file():
        r.fail("scenarios", f"{s!r}: no such scenario file ({path})")
    return str(path.resolve())


def parse_campaign(data: dict[str, Any], source: str) -> Campaign:
    """A :class:`Campaign` from a parsed TOML document; UserError names the key at fault."""
    from tiltquad_px4.sim.scenarios import BUILTIN

    r = _Table(source, "", data)
    name = r.string("name")
    desc = _optional(r, "description", r.string, "")
    vehicle = _optional(r, "vehicle", r.string, "aliv3")
    sc = r.raw("scenarios")
    if not isinstance(sc, list) or not sc or not all(isinstance(s, str) and s for s in sc):
        r.fail("scenarios", "must be a non-empty list of scenario names or files")
    if len(set(sc)) != len(sc):
        r.fail("scenarios", "a scenario is listed twice")
    samples = _int(r, "samples", 1, MAX_SAMPLES)
    seed = _optional(r, "seed", lambda n: _int(r, n, 0, 2**32 - 1), 0)
    chunk = _optional(r, "chunk", lambda n: _int(r, n, 1, 10_000), 8)
    weights = "tuned"
    if "controller" in r.table:
        c = r.table_at("controller")
        weights = _optional(c, "weights", lambda n: c.choice(n, sorted(WEIGHT_SETS)), "tuned")
        c.done()
    wind = _read_wind(r.table_at("wind")) if "wind" in r.table else Wind()
    params = []
    if "parameter" in r.table:
        raw = r.raw("parameter")
        if not isinstance(raw, list):
            r.fail("parameter", "must be an array of tables ([[parameter]])")
        for i, t in enumerate(raw):
            params.append(_read_parameter(_Table(source, f"parameter[{i}]", t),
                                          set(Wind().as_dict())))
    keys = [p.key for p in params]
    for i, k in enumerate(keys):
        if k in keys[:i]:
            r.fail(f"parameter[{i}].key", f"{k!r} is drawn twice")
    criteria = {}
    if "criteria" in r.table:
        cr = r.table_at("criteria")
        for s in list(cr.table):
            if s not in sc:
                cr.fail(cr.key(s), "not one of the campaign's scenarios")
            criteria[s] = _read_criteria(cr.table_at(s))
        cr.done()
    r.done()
    sc = [_scenario_path(r, s, BUILTIN) for s in sc]
    return Campaign(name, source, desc, vehicle, tuple(sc), samples, seed, chunk, weights,
                    tuple(params), wind, criteria)


def load_campaign(spec: str | Path) -> Campaign:
    """A built-in campaign by name (``aliv3-robustness``) or a campaign TOML file by path."""
    spec = str(spec)
    builtin = spec in BUILTIN_CAMPAIGNS
    source: Any = (resources.files("tiltquad_px4.campaign") / f"{spec}.toml" if builtin
                   else Path(spec))
    if not builtin and not source.is_file():
        raise UserError(f"{spec}: no such campaign file, and not a built-in campaign "
                        f"({', '.join(BUILTIN_CAMPAIGNS)})")
    try:
        return parse_campaign(_toml(source.read_text(encoding="utf-8"), spec), spec)
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{spec}: cannot read: {exc}") from None


def _toml(text: str, source: str) -> dict[str, Any]:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{source}: not valid TOML: {exc}") from None
