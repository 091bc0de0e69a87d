"""Benchmark: ``model identify`` on a 10-minute ULog, against pyulog's parse of the same file.

Target: identification (reading the log included) <= 10 s.  The 10-minute ULog is built
here: the simulator flies the ``identification`` scenario (75 s) with a changed ALIV3, and
the recording is written as a PX4 ULog (``sensor_combined`` and ``actuator_motors`` /
``actuator_servos`` at the recording's 40 Hz, ``actuator_outputs`` at 10 Hz as PX4's default
profile logs it, ``vehicle_land_detected``; SYS_AUTOSTART 14100, THR_MDL_FAC 1) eight times
over, one copy after the other: 600 s.  Both are timed in this process after a warm-up,
median of the runs.

Run: ``PYTHONPATH=. python benchmarks/bench_identify.py [--repeat N] [--results FILE]``
"""

from __future__ import annotations

import argparse
import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import Target, add_results_option, write_results

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 10.0
COPIES = 8

FORMATS = {
    "sensor_combined": "uint64_t timestamp;float[3] gyro_rad;float[3] accelerometer_m_s2;",
    "actuator_motors": "uint64_t timestamp;float[12] control;",
    "actuator_servos": "uint64_t timestamp;float[8] control;",
    "actuator_outputs": "uint64_t timestamp;uint32_t noutputs;float[16] output;",
    "vehicle_land_detected": "uint64_t timestamp;bool landed;",
}


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _param(name: str, ctype: str, value: bytes) -> bytes:
    key = f"{ctype} {name}".encode()
    return _msg(b"P", bytes([len(key)]) + key + value)


def write_ulog(path: Path, rec: dict, copies: int) -> float:
    """The recording ``rec`` (read_recording) as a ULog of ``copies`` copies; its length, s."""
    pwm, imu = rec["/actuators/pwm"], rec["/sensors/imu"]
    t_pwm, t_imu = pwm["t"], imu["t"]
    span = float(t_imu[-1]) + 0.025
    out = [b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0),
           _msg(b"B", bytes(40))]
    ids = {}
    for i, (name, fmt) in enumerate(FORMATS.items()):
        out.append(_msg(b"F", f"{name}:{fmt}".encode()))
        ids[name] = i
    out += [_param("SYS_AUTOSTART", "int32_t", struct.pack("<i", 14100)),
            _param("THR_MDL_FAC", "float", struct.pack("<f", 1.0))]
    for name, i in ids.items():
        out.append(_msg(b"A", struct.pack("<BH", 0, i) + name.encode()))
    motors = ((pwm["motor_us"] - 1000.0) / 1000.0) ** 2     # THR_MDL_FAC 1: thrust = x^2
    servos = (pwm["servo_us"] - 1500.0) / 500.0
    rows = []
    for c in range(copies):
        off = c * span
        for k, t in enumerate(t_imu):
            data = struct.pack("<Q6f", int((t + off) * 1e6), *imu["gyro"][k], *imu["accel"][k])
            rows.append((t + off, 0, data))
        for k, t in enumerate(t_pwm):
            us = int((t + off) * 1e6)
            rows.append((t + off, 1, struct.pack("<Q12f", us, *motors[k], *[0.0] * 8)))
            rows.append((t + off, 2, struct.pack("<Q8f", us, *servos[k], *[0.0] * 4)))
            if k % 4 == 0:
                vals = list(pwm["motor_us"][k]) + list(pwm["servo_us"][k]) + [0.0] * 8
                rows.append((t + off, 3, struct.pack("<QI16f", us, 8, *vals)))
        for t in np.arange(0.0, span, 1.0):
            rows.append((t + off, 4, struct.pack("<Q?", int((t + off) * 1e6), False)))
    rows.sort(key=lambda r: (r[0], r[1]))
    out += [_msg(b"D", struct.pack("<H", i) + data) for _, i, data in rows]
    path.write_bytes(b"".join(out))
    return copies * span


def build_log(folder: Path) -> tuple[Path, Path]:
    """Fly the identification scenario with a changed vehicle; its 10-minute ULog."""
    import tomli_w

    from tiltquad_px4.cli import main
    from tiltquad_px4.model.vehicle import load_vehicle, vehicle_to_dict
    from tiltquad_px4.recording import read_recording

    doc = vehicle_to_dict(load_vehicle("aliv3"))
    doc["name"] = "aliv3-bench"
    next(iter(doc["propellers"].values()))["kt"] *= 0.9
    doc["inertia"][0] *= 1.2
    (folder / "changed.toml").write_text(tomli_w.dumps(doc), encoding="utf-8")
    assert main(["sim", "run", "identification", "--vehicle", str(folder / "changed.toml"),
                 "--out", str(folder / "run"), "--no-plots"]) == 0
    ulog = folder / "ten-minutes.ulg"
    length = write_ulog(ulog, read_recording(folder / "run" / "run.mcap"), COPIES)
    print(f"built {ulog.name}: {length:.0f} s of flight, {ulog.stat().st_size / 1e6:.1f} MB")
    return ulog, folder / "run" / "run.mcap"


def measure(ulog: Path, out: Path, repeat: int) -> dict:
    from pyulog import ULog

    from tiltquad_px4.identify.run import identify_logs
    from tiltquad_px4.model.vehicle import load_vehicle

    base = load_vehicle("aliv3")
    identify_logs([str(ulog)], base, out / "warm.toml", progress=False)      # compile, import
    ULog(str(ulog))
    parse, ident = [], []
    for i in range(repeat):
        t0 = time.perf_counter()
        ULog(str(ulog))
        parse.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        result = identify_logs([str(ulog)], base, out / f"id{i}.toml", progress=False)
        ident.append(time.perf_counter() - t0)
    tp, ti = statistics.median(parse), statistics.median(ident)
    kt = result.values["KT"].value / (base.rotors[0].propeller.kt * 0.9) - 1
    print(f"pyulog.ULog(path) parse:        median {tp:6.2f} s (n={len(parse)})")
    print(f"model identify (read + fit):    median {ti:6.2f} s (n={len(ident)}), "
          f"target <= {TARGET_S:g} s; {ti / tp:.1f}x the parse")
    print(f"KT identified {100 * kt:+.2f} % from the truth")
    return {"identify_s": ti, "pyulog_parse_s": tp, "identify_to_parse_ratio": ti / tp,
            "kt_error_percent": 100 * kt, "log_minutes": COPIES * 75.0 / 60.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="timed runs (default 3)")
    add_results_option(ap, "bench_identify")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        ulog, _ = build_log(folder)
        fig = measure(ulog, folder, max(1, args.repeat))
    ok = write_results(args.results, "bench_identify", fig,
                       [Target("identify_s", "<=", TARGET_S)], {"repeat": args.repeat})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
