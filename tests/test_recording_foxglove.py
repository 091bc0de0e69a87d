"""Foxglove's well-known schemas in the recordings: valid messages (checked with a JSON-schema
validator against Foxglove's field definitions), frames chained from the world to each rotor
(against the model's rotor positions and thrust directions), the shipped layout, and the live
WebSocket server on 127.0.0.1."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import struct
import threading
from importlib import resources
from pathlib import Path

import jsonschema
import numpy as np
import orjson
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from sitl_bridge import BridgeConfig
from tests.px4_standin.harness import BridgeThread, start_standin
from tiltquad_px4.errors import UserError
from tiltquad_px4.model.actuators import steady_servo_angle
from tiltquad_px4.model.dynamics import thrust_directions
from tiltquad_px4.recording import CHANNELS, Recorder, read_recording
from tiltquad_px4.recording.scene import SCENE_TOPICS, VehicleScene
from tiltquad_px4.recording.wellknown import REQUIRED
from tiltquad_px4.sim.run import SIM_CHANNELS, run_to_folder
from tiltquad_px4.sim.scenarios import load_scenario

REPO = Path(__file__).resolve().parents[1]
OLD_RECORDING = REPO / "tests" / "data" / "recording" / "format1-mcap-writer.mcap"


def _messages(path: Path) -> dict[str, list[tuple[int, dict, dict]]]:
    """topic -> [(log_time, message, JSON schema)] of the Foxglove channels, via mcap."""
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages():
            if schema.name.startswith("foxglove."):
                assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                assert schema.name == "foxglove." + SCENE_TOPICS[channel.topic]
                out.setdefault(channel.topic, []).append(
                    (msg.log_time, json.loads(msg.data), json.loads(schema.data)))
    return out


def _check_valid(fox: dict[str, list]) -> None:
    assert set(fox) == set(SCENE_TOPICS)
    for topic, msgs in fox.items():
        for _, m, schema in msgs:
            jsonschema.validate(m, schema)
            assert set(REQUIRED[SCENE_TOPICS[topic]]) <= m.keys()


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory, aliv3):
    """A 6 s position-steps run (the rotors tilt for the lateral steps)."""
    out = tmp_path_factory.mktemp("sim")
    sc = dataclasses.replace(load_scenario("position-steps"), duration=6.0)
    run_to_folder(aliv3, sc, out, seed=2, plots=False, progress=False)
    return out / "run.mcap"


def test_sim_run_has_valid_foxglove_messages_at_their_rates(sim_run):
    fox = _messages(sim_run)
    _check_valid(fox)
    tf_times = np.array([t for t, _, _ in fox["/tf"]]) / 1e9
    assert np.diff(tf_times) == pytest.approx(0.04, abs=0.011)      # 25 Hz of simulated time
    assert len(fox["/scene"]) == 6                                   # once a second
    scene = fox["/scene"][0][1]
    rotor_entities = [e for e in scene["entities"] if e["frame_id"].startswith("rotor/")]
    assert len(rotor_entities) == 4 and all(e["cylinders"] for e in rotor_entities)
    last_path = fox["/trajectory"][-1][1]
    assert last_path["frame_id"] == "world" and len(last_path["poses"]) >= 25
    assert fox["/reference/path"][-1][1]["poses"]


def test_json_channels_unchanged_and_foxglove_channels_not_decoded(sim_run):
    rec = read_recording(sim_run)
    assert rec.problems == [] and rec.closed
    ours = set(CHANNELS) | {c.topic for c in SIM_CHANNELS}
    assert set(rec) <= ours and "/truth/state" in rec
    assert set(SCENE_TOPICS) <= set(rec.inventory)
    assert rec.schemas["/truth/state"] == "tiltquad_px4.VehicleState"


def _compose(chain: list[dict]) -> tuple[Rotation, np.ndarray]:
    """The pose of the last child in the first parent: R, t with x_parent = R x_child + t."""
    rot, t = Rotation.identity(), np.zeros(3)
    for tf in chain:
        q = tf["rotation"]
        r = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]])
        tr = np.array([tf["translation"][k] for k in "xyz"])
        t = t + rot.apply(tr)
        rot = rot * r
    return rot, t


def _check_chain(vehicle, tf_msg: dict, state: dict, servo_us: list[float]) -> float:
    """Compose map -> world -> body -> rotor for every rotor; compare with the model."""
    by_child = {tf["child_frame_id"]: tf for tf in tf_msg["transforms"]}
    r_body = Rotation.from_euler("ZYX", [state["yaw"], state["pitch"], state["roll"]])
    p_body = np.array([state["x"], state["y"], state["z"]])
    angles = np.array([steady_servo_angle(s, u) for s, u in zip(vehicle.servos, servo_us)])
    dirs = thrust_directions(vehicle, angles)
    ned_in_map = Rotation.from_euler("x", math.pi)
    worst = 0.0
    for i, rotor in enumerate(vehicle.rotors):
        chain = [by_child["world"], by_child["body"], by_child[f"rotor/{rotor.name}"]]
        assert [c["parent_frame_id"] for c in chain] == ["map", "world", "body"]
        rot, t = _compose(chain)
        want = ned_in_map.apply(p_body + r_body.apply(rotor.position))
        np.testing.assert_allclose(t, want, atol=1e-9)
        z_axis = rot.apply([0.0, 0.0, 1.0])       # the rotor frame's z: the thrust direction
        d = dirs[i] / np.linalg.norm(dirs[i])
        np.testing.assert_allclose(z_axis, ned_in_map.apply(r_body.apply(d)), atol=1e-9)
        worst = max(worst, float(np.degrees(np.arccos(np.clip(-d[2], -1, 1)))))
    return worst


def test_transforms_chain_from_world_to_each_tilted_rotor(tmp_path, aliv3):
    """Chosen attitude and servo commands, far from level and trim."""
    path = tmp_path / "tilted.mcap"
    state = {"roll": 0.4, "pitch": -0.3, "yaw": 2.0, "x": 1.5, "y": -2.0, "z": -3.0,
             "vx": 0.0, "vy": 0.0, "vz": 0.0, "p": 0.0, "q": 0.0, "r": 0.0}
    servo_us = [1350.0, 1680.0, 1590.0, 1420.0][: aliv3.n_servos]
    with Recorder(path, scene=VehicleScene(aliv3)) as rec:
        rec.write("/actuators/pwm", 0.0, {"motor_us": [1500.0] * 4, "servo_us": servo_us})
        rec.write("/truth/state", 0.0, state)
    (_, tf, _), = _messages(path)["/tf"]
    assert _check_chain(aliv3, tf, state, servo_us) > 5.0     # some rotor is really tilted


def test_transforms_of_a_sim_run_match_its_recorded_state(sim_run, aliv3):
    fox = _messages(sim_run)
    rec = read_recording(sim_run, topics=["/truth/state", "/actuators/pwm"])
    truth, pwm = rec["/truth/state"], rec["/actuators/pwm"]
    worst = 0.0
    for t_ns, tf, _ in fox["/tf"][::10]:
        i = int(np.argmin(np.abs(truth["t"] - t_ns / 1e9)))
        assert truth["t"][i] == pytest.approx(t_ns / 1e9, abs=1e-9)
        state = {k: float(truth[k][i]) for k in ("roll", "pitch", "yaw", "x", "y", "z")}
        j = int(np.searchsorted(pwm["t"], t_ns / 1e9, side="left")) - 1   # command before
        servo = pwm["servo_us"][j].tolist() if j >= 0 else [1500.0] * aliv3.n_servos
        worst = max(worst, _check_chain(aliv3, tf, state, servo))
    assert worst > 0.5                                   # the lateral steps tilt the rotors


def test_bridge_recording_has_valid_foxglove_messages(aliv3, tmp_path):
    rec = tmp_path / "bridge.mcap"
    cfg = BridgeConfig(port=0, speed=0.0, free_run_speed=5.0, stall_timeout_s=10.0,
                       record_path=str(rec), duration_s=3.0)
    bt = BridgeThread(aliv3, cfg)
    proc = start_standin(bt.port, tmp_path / "wd", PX4_STANDIN_MISSION="hover")
    bt.join(60.0)
    out, _ = proc.communicate(timeout=20)
    assert bt.error is None, f"{bt.error}\n{out}"
    fox = _messages(rec)
    _check_valid(fox)
    assert len(fox["/tf"]) >= 70                           # 25 Hz over 3 s
    data = read_recording(rec, topics=["/truth/state"])
    assert data.problems == []
    t_ns, tf, _ = fox["/tf"][-1]
    truth = data["/truth/state"]
    i = int(np.argmin(np.abs(truth["t"] - t_ns / 1e9)))
    body = next(x for x in tf["transforms"] if x["child_frame_id"] == "body")
    np.testing.assert_allclose([body["translation"][k] for k in "xyz"],
                               [truth[k][i] for k in "xyz"], atol=1e-12)


def test_old_recordings_still_read():
    """A file of the first writer (the mcap package's, before the Foxglove channels)."""
    rec = read_recording(OLD_RECORDING)
    assert rec.closed and rec.problems == []
    assert rec.metadata["format_version"] == "1" and rec.metadata["vehicle"] == "aliv3"
    np.testing.assert_allclose(rec["/truth/state"]["t"], np.arange(50) * 0.01)
    np.testing.assert_allclose(rec["/truth/state"]["z"], -1.0 - 0.01 * np.arange(50))
    assert np.isnan(rec["/actuators/pwm"]["servo_us"][:, 1]).all()


def _layout() -> dict:
    text = resources.files("tiltquad_px4.recording").joinpath("foxglove-layout.json")
    return json.loads(text.read_text(encoding="utf-8"))


def _topic_paths(node) -> list[str]:
    if isinstance(node, dict):
        keys = [k for k in node if k.startswith("/")]
        return keys + [p for v in node.values() for p in _topic_paths(v)]
    if isinstance(node, list):
        return [p for v in node for p in _topic_paths(v)]
    return [node] if isinstance(node, str) and node.startswith("/") else []


def test_layout_parses_and_names_recorded_topics(sim_run):
    layout = _layout()
    assert {"configById", "layout"} <= layout.keys()
    panels = layout["configById"]
    three_d = [v for k, v in panels.items() if k.startswith("3D!")]
    assert three_d and three_d[0]["followTf"] == "body"
    inventory = read_recording(sim_run).inventory
    paths = _topic_paths(panels)
    assert len(paths) >= 8
    for p in paths:
        topic = p.split(".")[0]
        assert topic in inventory, f"layout names {p}, not in a sim run recording"
        if topic in CHANNELS and "." in p:
            field = p.split(".")[1].split("[")[0]
            assert field in CHANNELS[topic].fields, p


async def _first_message(port: int, topic: str) -> tuple[dict, dict]:
    import websockets

    uri = f"ws://127.0.0.1:{port}"
    async with websockets.connect(uri, subprotocols=["foxglove.sdk.v1"]) as ws:
        channels: dict[int, dict] = {}
        while True:
            frame = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(frame, str):
                m = json.loads(frame)
                if m.get("op") == "advertise":
                    for ch in m["channels"]:
                        channels[ch["id"]] = ch
                        if ch["topic"] == topic:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": 7, "channelId": ch["id"]}]}))
            elif frame[0] == 1:                       # message data: op, sub id, time, payload
                sub, _ = struct.unpack_from("<IQ", frame, 1)
                assert sub == 7
                ch = next(c for c in channels.values() if c["topic"] == topic)
                return ch, orjson.loads(frame[13:])


def test_live_server_serves_the_channels_over_a_websocket(tmp_path, aliv3):
    path = tmp_path / "live.mcap"
    stop = threading.Event()
    with Recorder(path, scene=VehicleScene(aliv3), live_port=0) as rec:
        port = rec.live_port
        assert port

        def feed() -> None:
            i = 0
            while not stop.is_set():
                rec.write("/truth/state", i * 0.01, {"roll": 0.1, "x": float(i), "y": 0.0,
                                                     "z": -1.0, "pitch": 0.0, "yaw": 0.0})
                i += 1
                stop.wait(0.005)

        th = threading.Thread(target=feed)
        th.start()
        try:
            ch, msg = asyncio.run(_first_message_when_up(port, "/truth/state", 10.0))
            ch_tf, tf = asyncio.run(_first_message_when_up(port, "/tf", 10.0))
        finally:
            stop.set()
            th.join()
    assert ch["schemaName"] == "tiltquad_px4.VehicleState" and ch["encoding"] == "json"
    assert msg["roll"] == 0.1 and msg["z"] == -1.0
    assert ch_tf["schemaName"] == "foxglove.FrameTransforms"
    jsonschema.validate(tf, json.loads(ch_tf["schema"]))
    assert read_recording(path)["/truth/state"]["roll"][0] == 0.1   # the file is written too


def test_live_port_in_use_is_a_user_error(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(UserError, match=f"--live-port {port}: cannot listen"):
            Recorder(tmp_path / "x.mcap", live_port=port)


_SHORT = 'name = "short"\nduration = 0.3\n[[step]]\ntime = 0.1\nsignal = "roll"\nvalue = 5.0\n'


def test_sim_run_live_option_runs_and_a_busy_port_is_refused(tmp_path, capsys):
    import socket

    from tiltquad_px4.cli import main

    sc = tmp_path / "short.toml"
    sc.write_text(_SHORT)
    assert main(["sim", "run", str(sc), "--out", str(tmp_path / "a"), "--no-plots",
                 "--live", "--live-port", "0"]) == 0
    assert set(SCENE_TOPICS) <= set(read_recording(tmp_path / "a" / "run.mcap").inventory)
    capsys.readouterr()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        code = main(["sim", "run", str(sc), "--out", str(tmp_path / "b"), "--no-plots",
                     "--live", "--live-port", str(port)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and f"--live-port {port}: cannot listen on 127.0.0.1" in err[0]


async def _first_message_when_up(port: int, topic: str, wait_s: float) -> tuple[dict, dict]:
    """:func:`_first_message` once the server listens (it starts with the bridge's session)."""
    from websockets.exceptions import ConnectionClosed

    loop = asyncio.get_running_loop()
    deadline = loop.time() + wait_s
    while True:
        try:
            return await _first_message(port, topic)
        except (OSError, ConnectionClosed):
            if loop.time() > deadline:
                raise
            await asyncio.sleep(0.05)


@pytest.mark.parametrize("record", [True, False], ids=["recorded", "live-only"])
def test_bridge_live_view_serves_the_session(aliv3, tmp_path, record):
    import socket

    with socket.socket() as s:                 # a free port for the live server
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "live.mcap"
    cfg = BridgeConfig(port=0, speed=1.0, free_run_speed=1.0, stall_timeout_s=10.0,
                       record_path=str(path) if record else None, duration_s=4.0)
    bt = BridgeThread(aliv3, cfg)
    bt.bridge.live_port = port
    proc = start_standin(bt.port, tmp_path / "wd", PX4_STANDIN_MISSION="hover")
    try:
        ch, msg = asyncio.run(_first_message_when_up(port, "/bridge/lockstep", 40.0))
    finally:
        bt.join(60.0)
        proc.communicate(timeout=20)
    assert bt.error is None
    assert path.exists() == record and list(tmp_path.glob("*.mcap")) == ([path] if record else [])
    assert ch["schemaName"] == "tiltquad_px4.Lockstep"
    assert msg["step"] >= 0 and msg["sim_time_us"] % 4000 == 0


def test_sitl_live_options_reach_the_bridge_of_a_run():
    """``sitl run --live`` words: parsed into RunOptions, given on to the bridge's command."""
    from sitl_bridge.run import RunOptions
    from tiltquad_px4.cli import build_parser
    from tiltquad_px4.cli.sim import live_port

    parser = build_parser()
    args = parser.parse_args(["sitl", "run", "--px4", "px4", "--live", "--live-port", "8790"])
    assert live_port(args) == 8790
    opts = RunOptions(px4="px4", live_port=live_port(args))
    again = parser.parse_args(["sitl", "run", *opts.argv()])
    assert (again.live, again.live_port) == (True, 8790)
    bridge = parser.parse_args(["sitl", "bridge", "--live"])
    assert live_port(bridge) == 8765
    assert live_port(parser.parse_args(["sitl", "bridge"])) is None
