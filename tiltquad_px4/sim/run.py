"""Run one scenario into a folder: DIR/run.mcap, DIR/metrics.json, DIR/summary.html (PNGs).

The glue between the simulator, the recording format and the metrics: the simulator streams
messages into a :class:`~tiltquad_px4.recording.Recorder` as it runs; metrics.json is computed
from the file read back (the recorded data), so a run and its numbers cannot disagree.  A
Ctrl-C closes the recording properly (everything up to the interrupt stays readable) and is
re-raised.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tiltquad_px4.errors import UserError
from tiltquad_px4.recording import Channel, Field, Recorder, read_recording
from tiltquad_px4.recording.scene import VehicleScene
from tiltquad_px4.sim.run_metrics import run_metrics
from tiltquad_px4.sim.scenarios import Scenario
from tiltquad_px4.sim.simulator import SimConfig, Simulation

__all__ = ["run_to_folder", "SIM_CHANNELS"]

_EST_FIELDS = {**{k: Field("number", "rad") for k in ("roll", "pitch", "yaw")},
               "z": Field("number", "m (NED)"), "vz": Field("number", "m/s (NED)"),
               "gyro_bias": Field("array", "rad/s", 3)}

#: the simulator's channels beyond the common set: both estimator families side by side
SIM_CHANNELS = (
    Channel("/estimate/thesis", "EstimateSummary",
            "Thesis-faithful estimators: attitude EKF (Algorithm 1) and altitude KF (4.4.15)",
            _EST_FIELDS),
    Channel("/estimate/improved", "ImprovedEstimate",
            "Improved estimators: quaternion complementary filter, model-aided altitude KF",
            {**_EST_FIELDS, "thrust_scale_error": Field("number", "1")}),
    Channel("/estimate/accel_aided", "EstimateSummary",
            "Quaternion complementary filter and the accelerometer-aided altitude KF",
            _EST_FIELDS),
)


def _progress_printer(label: str) -> Callable[[float], None]:
    last = [-1]

    def show(frac: float) -> None:
        pct = int(frac * 100)
        if pct // 10 != last[0] // 10:
            last[0] = pct
            print(f"\r  {label}: {pct:3d} %", end="", file=sys.stderr, flush=True)
    return show


def run_to_folder(vehicle: Any, scenario: Scenario, out_dir: str | Path, seed: int = 0,
                  config: SimConfig | None = None, mixer: Callable | None = None,
                  plots: bool = True, progress: bool = True, linear_model: Any = None,
                  extra_info: dict | None = None, live_port: int | None = None,
                  png: bool = False, model_vehicle: Any = None) -> dict:
    """Simulate ``scenario`` and write run.mcap, metrics.json and, with ``plots``, the
    interactive summary.html (:mod:`tiltquad_px4.sim.page`) into ``out_dir``; with ``png``
    also the PNG figures for print. ``model_vehicle``: the vehicle the autopilot was designed
    for (trim, LQR, thrust model), default ``vehicle``.

    The recording carries Foxglove's frames and scene of the vehicle
    (:class:`~tiltquad_px4.recording.scene.VehicleScene`); with ``live_port`` its channels are
    also served live on a Foxglove WebSocket server at 127.0.0.1 while the run goes.
    Returns the metrics dict (also written to metrics.json) with the real-time factor.
    """
    config = config if config is not None else SimConfig()
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot create the output folder: {exc.strerror}") from None
    sim = Simulation(vehicle, scenario, config, seed=seed, mixer=mixer, linear_model=linear_model,
                     model_vehicle=model_vehicle)
    info = {"vehicle": vehicle.name, "seed": seed, "controller": config.controller,
            "estimator": config.estimator, "weights": config.weights.source,
            "attitude_rate_hz": config.attitude_rate, "altitude_rate_hz": config.altitude_rate,
            "plant_rate_hz": config.plant_rate, **(extra_info or {})}
    mcap_path = out / "run.mcap"
    show = _progress_printer(scenario.name) if progress else None
    with Recorder(mcap_path, metadata={"scenario": scenario.name, **info},
                  extra_channels=SIM_CHANNELS, scene=VehicleScene(vehicle),
                  live_port=live_port) as rec:
        if rec.live_port is not None and progress:
            print(f"  live view: ws://127.0.0.1:{rec.live_port}", file=sys.stderr)
        try:
            result = sim.run(rec.write, progress=show)
        finally:
            if progress:
                print(file=sys.stderr)
    data = read_recording(mcap_path)
    info["real_time_factor"] = round(result.real_time_factor, 1)
    info["wall_time_s"] = round(result.wall_time_s, 3)
    metrics = run_metrics(data, scenario, info)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    if plots or png:
        _write_figures(data, metrics, scenario, out, page=plots, png=png)
    return metrics


def _write_figures(data: Any, metrics: dict, scenario: Scenario, out: Path, page: bool,
                   png: bool) -> None:
    """summary.html (with ``page``) and the PNG figures (with ``png``) of a run read back."""
    images: list[str] = []
    if png:
        from tiltquad_px4.sim.plots import plot_run

        images = [p.name for p in plot_run(data, out, scenario.name)]
    if page:
        from tiltquad_px4.sim.page import run_page

        (out / "summary.html").write_text(run_page(data, metrics, scenario.description, images),
                                          encoding="utf-8")
