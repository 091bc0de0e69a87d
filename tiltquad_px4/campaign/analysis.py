"""What a campaign's rows say: pass rate with its confidence interval, the worst samples and
the parameters that drive failures.

The sensitivity ranking is Spearman's rank correlation of each drawn parameter with the
sample's worst margin (its worst criterion value over its limit, over every scenario), and
with failing. Rank correlations read the Monte Carlo samples the pass rate comes from (a
Sobol or Morris design would need runs of its own, spread as the design wants rather than as
a real build), are unaffected by the margins' scale (a never-settling step is infinitely
late) and are meaningful from a few dozen samples on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["PassRate", "Sensitivity", "by_sample", "pass_rate", "sensitivity",
           "worst_samples"]

#: confidence level of the pass rate's interval
CONFIDENCE = 0.95


@dataclass(frozen=True)
class PassRate:
    """Passed samples of all, with the Wilson score interval at CONFIDENCE."""

    passed: int
    total: int
    low: float
    high: float

    @property
    def rate(self) -> float:
        """passed / total (NaN for no samples)."""
        return self.passed / self.total if self.total else math.nan


@dataclass(frozen=True)
class Sensitivity:
    """One parameter's Spearman correlation with the worst margin and with failing."""

    parameter: str
    rho_margin: float
    rho_fail: float


def by_sample(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per sample: its parameters, seed, pass (every scenario) and worst margin."""
    out: dict[int, dict[str, Any]] = {}
    for r in rows:
        s = out.setdefault(r["sample"], {"sample": r["sample"], "seed": r["seed"],
                                         "pass": True, "worst_margin": 0.0, "worst": None,
                                         **{k: v for k, v in r.items()
                                            if k.startswith("param.")}})
        s["pass"] = s["pass"] and bool(r["pass"])
        if s["worst"] is None or r["worst_margin"] > s["worst_margin"]:
            s["worst_margin"], s["worst"] = r["worst_margin"], r["scenario"]
    return [out[k] for k in sorted(out)]


def pass_rate(samples: list[dict[str, Any]], key: str = "pass") -> PassRate:
    """The pass rate of ``samples`` (records of :func:`by_sample` or rows) and its interval."""
    from scipy.stats import binomtest

    n = len(samples)
    k = sum(1 for s in samples if s[key])
    if n == 0:
        return PassRate(0, 0, math.nan, math.nan)
    ci = binomtest(k, n).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
    return PassRate(k, n, float(ci.low), float(ci.high))


def worst_samples(samples: list[dict[str, Any]], n: int = 5) -> list[dict[str, Any]]:
    """The ``n`` samples of the largest worst margin, worst first."""
    return sorted(samples, key=lambda s: (-_finite(s["worst_margin"]), s["sample"]))[:n]


def _finite(v: float) -> float:
    return 1e300 if v is None or not math.isfinite(v) else float(v)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return 0.0
    return float(spearmanr(x, y).statistic)


def sensitivity(samples: list[dict[str, Any]]) -> list[Sensitivity]:
    """Every drawn parameter ranked by |rho| with the worst margin (largest first)."""
    if len(samples) < 3:
        return []
    margin = np.array([_finite(s["worst_margin"]) for s in samples])
    fail = np.array([0.0 if s["pass"] else 1.0 for s in samples])
    out = []
    for key in (k for k in samples[0] if k.startswith("param.")):
        x = np.array([s[key] for s in samples], dtype=float)
        out.append(Sensitivity(key[6:], _spearman(x, margin), _spearman(x, fail)))
    return sorted(out, key=lambda s: (-abs(s.rho_margin), s.parameter))
