"""PNG plots of a simulator run, laid out like the thesis' figures 4.1-4.11 (reads arrays only)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DEG", "plot_run"]

DEG = 180.0 / np.pi


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _every(n: int, max_points: int = 3000) -> slice:
    return slice(None, None, max(1, n // max_points))


def plot_run(rec: Any, out_dir: Path, title: str) -> list[Path]:
    """Write attitude.png, position.png, actuators.png and estimation.png; return the paths."""
    plt = _mpl()
    out_dir = Path(out_dir)
    paths = [_plot_attitude(plt, rec, out_dir, title), _plot_position(plt, rec, out_dir, title),
             _plot_actuators(plt, rec, out_dir, title)]
    if "/estimate/thesis" in rec and "/estimate/improved" in rec:
        paths.append(_plot_estimation(plt, rec, out_dir, title))
    alt_topics = [(t, lab) for t, lab in (("/estimate/accel_aided", "accelerometer-aided KF"),
                                          ("/estimate/improved", "model-aided KF"))
                  if t in rec and len(rec[t]["t"])]
    if alt_topics:
        paths.append(_plot_altitude_error(plt, rec, alt_topics, out_dir, title))
    return paths


def _truth_and_reference(rec: Any) -> tuple[Any, Any, slice, slice]:
    tr, ref = rec["/truth/state"], rec["/reference"]
    return tr, ref, _every(len(tr["t"])), _every(len(ref["t"]))


def _plot_attitude(plt: Any, rec: Any, out_dir: Path, title: str) -> Path:
    """Roll, pitch, yaw response against the reference (figs. 4.1-4.3)."""
    def deg(k: str, y: np.ndarray) -> np.ndarray:
        return (np.unwrap(y) if k == "yaw" else y) * DEG

    return _plot_tracking(plt, rec, out_dir / "attitude.png", f"{title}: attitude",
                          ("roll", "pitch", "yaw"), deg, lambda k: f"{k} [deg]")


def _plot_position(plt: Any, rec: Any, out_dir: Path, title: str) -> Path:
    """x, y and height response against the reference."""
    def height_up(k: str, y: np.ndarray) -> np.ndarray:
        return -1.0 * y if k == "z" else 1.0 * y

    return _plot_tracking(plt, rec, out_dir / "position.png", f"{title}: position (NED)",
                          ("x", "y", "z"), height_up,
                          lambda k: "height -z [m]" if k == "z" else f"{k} [m]")


def _plot_tracking(plt: Any, rec: Any, path: Path, title: str, keys: tuple[str, ...],
                   scale: Callable[[str, np.ndarray], np.ndarray],
                   ylabel: Callable[[str], str]) -> Path:
    """One panel per signal: the truth's response and the reference, dashed."""
    tr, ref, st, sr = _truth_and_reference(rec)
    fig, axes = plt.subplots(len(keys), 1, figsize=(8, 7), sharex=True)
    for ax, k in zip(axes, keys):
        ax.plot(tr["t"][st], scale(k, tr[k])[st], label="response")
        ax.plot(ref["t"][sr], scale(k, ref[k])[sr], "--", label="reference")
        ax.set_ylabel(ylabel(k))
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path, plt)


def _plot_actuators(plt: Any, rec: Any, out_dir: Path, title: str) -> Path:
    """Motor and servo PWM commands (fig. 5.8 layout)."""
    pwm = rec["/actuators/pwm"]
    sp = _every(len(pwm["t"]))
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i in range(pwm["motor_us"].shape[1]):
        axes[0].plot(pwm["t"][sp], pwm["motor_us"][sp, i], label=f"motor {i + 1}")
    for i, name in enumerate(("phi2", "phi4", "theta2", "theta4")[:pwm["servo_us"].shape[1]]):
        axes[1].plot(pwm["t"][sp], pwm["servo_us"][sp, i], label=name)
    axes[0].set_ylabel("motor PWM [us]")
    axes[1].set_ylabel("servo PWM [us]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=4)
    axes[0].set_title(f"{title}: actuator commands (fig. 5.8 layout)")
    axes[-1].set_xlabel("time [s]")
    return _save(fig, out_dir / "actuators.png", plt)


def _plot_estimation(plt: Any, rec: Any, out_dir: Path, title: str) -> Path:
    """Thesis and improved estimates against the truth (figs. 4.8, 4.9)."""
    tr, _, st, _ = _truth_and_reference(rec)
    fig, axes = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    for ax, k in zip(axes, ("roll", "pitch", "yaw", "z", "vz")):
        scale = DEG if k in ("roll", "pitch", "yaw") else (-1.0)
        f = np.unwrap if k == "yaw" else (lambda a: a)
        ax.plot(tr["t"][st], f(tr[k][st]) * scale, "k", lw=1.5, label="truth")
        for topic, lab in (("/estimate/thesis", "thesis EKF/KF"),
                           ("/estimate/improved", "improved")):
            e = rec[topic]
            se = _every(len(e["t"]))
            ax.plot(e["t"][se], f(e[k][se]) * scale, lw=0.8, label=lab)
        unit = "deg" if k in ("roll", "pitch", "yaw") else ("m" if k == "z" else "m/s")
        name = {"z": "height", "vz": "climb rate"}.get(k, k)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{title}: estimation (figs. 4.8, 4.9)")
    axes[-1].set_xlabel("time [s]")
    return _save(fig, out_dir / "estimation.png", plt)


def _plot_altitude_error(plt: Any, rec: Any, topics: list[tuple[str, str]], out_dir: Path,
                         title: str) -> Path:
    """Height and climb-rate error of each altitude filter in ``topics`` (up positive)."""
    tr = rec["/truth/state"]
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for topic, lab in topics:
        e = rec[topic]
        for ax, k in zip(axes, ("z", "vz")):
            err = -(np.asarray(e[k]) - np.interp(e["t"], tr["t"], tr[k]))   # up positive
            ax.plot(e["t"], err * (100.0 if k == "z" else 1.0), lw=0.8, label=lab)
    axes[0].axhspan(-2.0, 2.0, color="0.85", zorder=0, label="+-2 cm")
    axes[0].set_ylabel("height error [cm]")
    axes[1].set_ylabel("climb-rate error [m/s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{title}: altitude estimate minus truth")
    axes[-1].set_xlabel("time [s]")
    return _save(fig, out_dir / "altitude_error.png", plt)


def _save(fig: Any, path: Path, plt: Any) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
