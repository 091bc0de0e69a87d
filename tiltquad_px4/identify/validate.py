"""``model validate``: how well a vehicle file predicts a flight.

The log's actuator commands are replayed through the model's plant
(:class:`tiltquad_px4.model.dynamics.Plant`, sections 2.3-2.5) over short windows; at each
window's start the plant is reset to the log's body rates, with the motor speeds and servo
angles that the command history gives through the vehicle's own actuator lags.  The
predicted rates, as means over the log's IMU intervals, are compared with the gyro:
VAF per axis of the rates and of the angular accelerations, and the rms prediction error
after 0.2, 0.5 and 1 s.  Attitude does not enter the rotational dynamics (no aerodynamic
moments in the model), so the plant flies level, high above its ground.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.formatting import text_table
from tiltquad_px4.identify.actuators import actuator_pwm_states
from tiltquad_px4.identify.data import IdentData, identification_data
from tiltquad_px4.model.dynamics import Plant, PlantArrays
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["HORIZONS_S", "WINDOW_S", "Validation", "validate_log", "validation_table"]

WINDOW_S = 1.0
HORIZONS_S = (0.2, 0.5, 1.0)
AXES = ("roll", "pitch", "yaw")


@dataclass
class Validation:
    """The scores of one vehicle file against one log."""

    log: str
    vehicle: str
    windows: int
    vaf_rates: dict[str, float]
    vaf_accelerations: dict[str, float]
    #: horizon (s) -> axis -> rms error of the predicted rate, rad/s
    errors: dict[float, dict[str, float]]
    #: per window: t, measured and predicted mean rates (n, 3)
    series: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)

    def to_dict(self) -> dict:
        """The JSON form (``validation.json``)."""
        return {"log": self.log, "vehicle": self.vehicle, "windows": self.windows,
                "window_s": WINDOW_S,
                "vaf_percent": {"rates": self.vaf_rates,
                                "accelerations": self.vaf_accelerations},
                "prediction_error": {f"{h:g}": {"rates": e, "unit": "rad/s rms"}
                                     for h, e in self.errors.items()}}


def _window_starts(d: IdentData) -> list[int]:
    """IMU edges that start a fully airborne window, one per WINDOW_S."""
    e, ok = d.t_imu, d.airborne
    starts, k = [], 1
    while k < e.size - 1:
        end = int(np.searchsorted(e, e[k] + WINDOW_S))
        if end >= e.size:
            break
        if ok[k - 1 : end].all():
            starts.append(k)
            k = end
        else:
            k += 1
    return starts


def _replay(plant: Plant, d: IdentData, k0: int, w0: np.ndarray, a0: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Predicted mean rates over the IMU intervals of the window from edge ``k0``: (interval
    indices, (n, 3) rates)."""
    e = d.t_imu
    end = int(np.searchsorted(e, e[k0] + WINDOW_S))
    rates0 = 0.5 * (d.gyro[k0 - 1] + d.gyro[k0])
    plant.reset(position=(0.0, 0.0, -1000.0), rates=tuple(rates0))
    nm = plant.arrays.n_motors
    plant.state[13 : 13 + nm] = w0
    plant.state[13 + nm : 13 + nm + a0.size] = a0
    k_cmd = int(np.searchsorted(d.t_pwm, e[k0], side="right")) - 1
    plant.state[13 + nm + a0.size :] = d.pwm[max(k_cmd, 0), nm:]
    t, dt = e[k0], plant.dt
    out = np.zeros((end - k0, 3))
    counts = np.zeros(end - k0)
    i = 0
    while i < end - k0:
        k_cmd = int(np.searchsorted(d.t_pwm, t + 0.5 * dt, side="right")) - 1
        plant.step(d.pwm[max(k_cmd, 0)], 1)
        t += dt
        while i < end - k0 and t > e[k0 + i + 1] + 1e-9:
            i += 1
        if i < end - k0:
            out[i] += plant.rates
            counts[i] += 1
    return np.arange(k0, end), out / np.maximum(counts, 1)[:, None]


def _vaf(measured: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    err = measured - predicted
    return {ax: float(100.0 * (1.0 - err[:, a].var() / max(measured[:, a].var(), 1e-300)))
            for a, ax in enumerate(AXES)}


def validate_log(path: str | Path, vehicle: Vehicle, out: str | Path | None = None
                 ) -> Validation:
    """Score ``vehicle`` on the log ``path``; with ``out``, write validation.json and
    rates.png there."""
    d = identification_data(path, vehicle)
    starts = _window_starts(d)
    if not starts:
        raise UserError(f"{path}: no airborne stretch of {WINDOW_S:g} s to replay")
    arrays = PlantArrays(vehicle)
    tau_m = vehicle.rotors[0].motor.time_constant
    tau_s = vehicle.servos[0].time_constant if vehicle.servos else 0.1
    edges = d.t_imu[starts]
    w, a, _ = actuator_pwm_states(arrays, d.t_pwm, d.pwm, np.r_[edges, edges[-1] + 1.0],
                                  tau_m, tau_s)
    plant = Plant(vehicle)
    series, meas, pred, acc_m, acc_p = [], [], [], [], []
    errors = {h: [] for h in HORIZONS_S}
    for j, k0 in enumerate(starts):
        idx, p = _replay(plant, d, k0, w[j], a[j])
        m = d.gyro[idx]
        t_end = d.t_imu[idx + 1]
        series.append((t_end, m, p))
        meas.append(m)
        pred.append(p)
        length = t_end - d.t_imu[idx]                     # each interval's length
        tbar = (0.5 * (length[:-1] + length[1:]))[:, None]
        acc_m.append(np.diff(m, axis=0) / tbar)
        acc_p.append(np.diff(p, axis=0) / tbar)
        elapsed = t_end - d.t_imu[k0]
        for h in HORIZONS_S:
            i = min(int(np.searchsorted(elapsed, h - 1e-9)), len(idx) - 1)
            errors[h].append(p[i] - m[i])
    rms = {h: {ax: float(np.sqrt(np.mean(np.square(np.array(v)[:, a]))))
               for a, ax in enumerate(AXES)} for h, v in errors.items()}
    result = Validation(Path(path).name, vehicle.name, len(starts),
                        _vaf(np.vstack(meas), np.vstack(pred)),
                        _vaf(np.vstack(acc_m), np.vstack(acc_p)), rms, series)
    if out is not None:
        _write(result, Path(out))
    return result


def _write(result: Validation, out: Path) -> None:
    """validation.json and rates.png (measured against predicted, the first windows)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot create the output folder: {exc.strerror}") from None
    (out / "validation.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n",
                                         encoding="utf-8")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 6.0), dpi=130, layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for j, (t, m, p) in enumerate(result.series[:20]):
        for a, ax in enumerate(axes):
            ax.plot(t, m[:, a], color="#1f77b4", lw=0.8, label="log" if j == 0 else None)
            ax.plot(t, p[:, a], color="#d62728", lw=0.8, ls="--",
                    label=f"model ({result.vehicle})" if j == 0 else None)
    for a, ax in enumerate(axes):
        ax.set_ylabel(f"{AXES[a]} rate [rad/s]")
        ax.grid(True, lw=0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel(f"time [s] (each {WINDOW_S:g} s window starts from the log's rates)")
    fig.savefig(out / "rates.png")


def validation_table(result: Validation) -> str:
    """VAF and prediction errors per axis as a text table."""
    rows = [[ax, f"{result.vaf_rates[ax]:.1f}", f"{result.vaf_accelerations[ax]:.1f}",
             *[f"{result.errors[h][ax]:.4f}" for h in HORIZONS_S]] for ax in AXES]
    head = ["axis", "VAF rates %", "VAF accel. %",
            *[f"error {h:g} s rad/s" for h in HORIZONS_S]]
    return (f"{result.vehicle} against {result.log}: {result.windows} windows of "
            f"{WINDOW_S:g} s\n" + text_table(head, rows, align="l" + "r" * (len(head) - 1)))
