"""``mixer generate --mocap`` (EKF2 on external vision, names as in PX4's source) and, with a
real PX4 SITL build (TILTQUAD_PX4_BUILD), a hover on motion capture with GPS off: the bridge's
simulated motion capture (``--mocap-port``, ``--no-gps``) through the forwarder as ODOMETRY to
PX4's onboard MAVLink port."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_landing_gear import px4_build
from tiltquad_px4.companion.mocap import MocapForwarder, UdpPoseSource, global_origin_fields
from tiltquad_px4.px4.generate import generate
from tiltquad_px4.px4.mocap import MOCAP_PARAMS

os.environ.setdefault("MAVLINK20", "1")


def test_generate_mocap_adds_ekf2_vision_settings(tmp_path):
    plain = {p: p.read_text() for p in generate("aliv3", tmp_path / "a", px4="both")}
    mocap = {p: p.read_text() for p in generate("aliv3", tmp_path / "b", px4="both", mocap=True)}
    assert len(plain) == len(mocap)
    for path, text in mocap.items():
        base = plain[tmp_path / "a" / path.relative_to(tmp_path / "b")]
        if path.suffix == ".mix":
            assert text == base
            continue
        assert text.startswith(base)                   # the same file, settings appended
        added = text[len(base):]
        for p in MOCAP_PARAMS:
            row = (f"1\t1\t{p.name}\t{p.value}\t{p.type}" if path.suffix == ".params"
                   else f"param set-default {p.name} {p.value}")
            assert row in added.splitlines(), (path.name, row)
    sitl = next(t for p, t in mocap.items() if p.name == "14100_aliv3" and "legacy" not in
                str(p))
    # the last default wins in PX4's rcS: GPS off after the SITL block's EKF2_GPS_CTRL 5
    sets = re.findall(r"^param set-default EKF2_GPS_CTRL (\d+)$", sitl, re.M)
    assert sets[-1] == "0"
    bits = int(next(p.value for p in MOCAP_PARAMS if p.name == "EKF2_EV_CTRL"))
    assert bits == 0b1011                                # hpos, vpos, yaw; no velocity


def test_mocap_parameter_names_and_values_exist_in_px4s_source():
    """Against PX4's parameter definitions (TILTQUAD_PX4_SRC: a PX4 source tree)."""
    src = os.environ.get("TILTQUAD_PX4_SRC")
    if not src or not (Path(src) / "src" / "modules" / "ekf2").is_dir():
        pytest.skip("set TILTQUAD_PX4_SRC to a PX4 source tree")
    yaml = "\n".join(p.read_text() for p in (Path(src) / "src/modules/ekf2").glob("*.yaml"))
    for p in MOCAP_PARAMS:
        m = re.search(rf"^    {p.name}:\n(.*?)(?=^    [A-Z0-9_]+:\n|\Z)", yaml, re.M | re.S)
        assert m, f"{p.name} is not a PX4 EKF2 parameter"
        body = m.group(1)
        kind = re.search(r"type: (\w+)", body).group(1)
        assert (kind == "float") == (p.type == 9), p.name
        if kind == "enum":
            assert re.search(rf"^\s+{p.value}: ", body, re.M), (p.name, p.value)
        if kind in ("float",):
            low = re.search(r"min: ([\d.]+)", body)
            assert low is None or float(p.value) >= float(low.group(1)), p.name


def _odometry_sender(instance: int):
    """ODOMETRY to PX4 SITL's onboard payload link (UDP 14280 + instance, px4-rc.mavlink),
    with the home's SET_GPS_GLOBAL_ORIGIN before every 100th from the 500th on: EKF2 takes an
    origin as the local frame's only once its height estimate runs (ekf_helper.cpp
    setAltOrigin; one before it offsets the local z by the origin's altitude), and again
    unchanged."""
    from pymavlink.dialects.v20 import common as mavlink2

    from sitl_bridge.config import Home

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink2.MAVLink(None, srcSystem=instance + 1, srcComponent=197)
    target = ("127.0.0.1", 14280 + instance)
    origin = mav.set_gps_global_origin_encode(**global_origin_fields(*Home().as_tuple(),
                                                                      instance + 1))
    sent = [0]

    def send(fields: dict) -> None:
        if sent[0] >= 500 and sent[0] % 100 == 0:
            sock.sendto(origin.pack(mav), target)
        sent[0] += 1
        sock.sendto(mav.odometry_encode(**fields).pack(mav), target)

    return sock, send


def test_real_px4_hovers_on_motion_capture_without_gps(tmp_path):
    build = px4_build()
    instance = int(os.environ.get("TILTQUAD_PX4_INSTANCE", "0"))
    generate("aliv3", tmp_path / "gen", px4="modern", mocap=True)
    airframe = tmp_path / "gen" / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3"
    src = UdpPoseSource("127.0.0.1", 0)
    sock, send = _odometry_sender(instance)
    fwd = MocapForwarder(src, send, rate_limit_hz=0.0)        # every pose: 100 Hz simulated
    fwd.start()
    out = tmp_path / "mocap"
    try:
        r = subprocess.run([sys.executable, "-m", "tiltquad_px4", "sitl", "run", "--px4", build,
                            "--airframe", str(airframe), "--maneuver", "hover", "--no-gps",
                            "--mocap-port", str(src.address[1]), "--no-netns",
                            "--client", "pymavlink", "--out", str(out), "--no-report",
                            "--instance", str(instance)],
                           capture_output=True, text=True, timeout=900)
    finally:
        fwd.stop()
        src.close()
        sock.close()
    assert fwd.counters.sent > 100, fwd.counters
    assert r.returncode == 0, r.stderr[-3000:]
    flight = json.loads((out / "run.json").read_text())["flight"]
    assert flight["landed"]
    error = hover_truth_error(out, flight["phases"])
    assert error["seconds"] >= 9.0 and error["max_m"] <= 0.1, error
    assert error["estimate_max_m"] <= 0.05, error       # EKF2 on the poses, not dead reckoning


def hover_truth_error(out: Path, phases: dict) -> dict:
    """The plant's worst distance from the 2 m hover point (its mean horizontal position)
    from 1 s after the take-off until the hover's end, and PX4's worst position-estimate
    error (vehicle_local_position against the truth) then."""
    import numpy as np
    from pyulog import ULog

    from tiltquad_px4.recording import read_recording

    truth = read_recording(out / "bridge.mcap")["/truth/state"]
    t = truth["t"]
    k = (t > phases["takeoff_done"] + 1.0) & (t < phases["hover_done"])
    x, y, z = truth["x"][k], truth["y"][k], truth["z"][k]
    d = np.sqrt((x - x.mean()) ** 2 + (y - y.mean()) ** 2 + (z + 2.0) ** 2)
    lp = ULog(str(next(out.glob("*.ulg")))).get_dataset("vehicle_local_position").data
    te = lp["timestamp"] / 1e6
    m = (te > t[k][0]) & (te < t[k][-1])
    est = np.stack([lp[a][m] - np.interp(te[m], t, truth[a]) for a in ("x", "y", "z")])
    return {"max_m": float(d.max()), "seconds": float(t[k][-1] - t[k][0]),
            "estimate_max_m": float(np.linalg.norm(est, axis=0).max())}
