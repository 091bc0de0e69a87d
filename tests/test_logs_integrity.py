"""Truncated and corrupted logs (damaged copies of the shared logs made here in tmp_path)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from pyulog import ULog

from tiltquad_px4.cli import main
from tiltquad_px4.logs import load_log

NEW = "pyulog__sample_px4_events.ulg"


@pytest.fixture(scope="module")
def ulog_bytes(shared_dir):
    return (shared_dir / "data" / "logs" / NEW).read_bytes()


def _messages(buf: bytes):
    """(offset, size, type) of every ULog message after the 16-byte header."""
    pos, out = 16, []
    while pos + 3 <= len(buf):
        size, typ = struct.unpack_from("<HB", buf, pos)
        out.append((pos, size, typ))
        pos += 3 + size
    return out


def _subscriptions(buf: bytes) -> dict[str, int]:
    subs = {}
    for pos, size, typ in _messages(buf):
        if typ == ord("A"):
            msg_id = struct.unpack_from("<H", buf, pos + 4)[0]
            subs[buf[pos + 6:pos + 3 + size].decode()] = msg_id
    return subs


def _data_of(buf: bytes, msg_id: int):
    return [(pos, size) for pos, size, typ in _messages(buf)
            if typ == ord("D") and struct.unpack_from("<H", buf, pos + 3)[0] == msg_id]


def test_truncated_ulog_is_detected_with_the_time_good_data_ends(tmp_path, ulog_bytes, capsys):
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(ulog_bytes[: int(len(ulog_bytes) * 0.6) + 7])   # mid-message
    u = ULog(str(cut))                     # pyulog itself reads it silently
    assert not u.file_corruption
    expect = (u.last_timestamp - u.start_timestamp) / 1e6
    log = load_log(cut)
    assert log.integrity.truncated
    assert log.integrity.good_until_s == pytest.approx(expect, abs=1e-6)
    out = tmp_path / "rep"
    assert main(["log", "report", str(cut), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "truncated" in err and f"good data ends at {expect:.3f} s" in err
    html = (out / "report.html").read_text()
    banner = html.index("Damaged log")
    assert banner < html.index("<h2>")                      # at the top of the report
    m = json.loads((out / "metrics.json").read_text())
    assert m["integrity"]["truncated"] and m["integrity"]["good_until_s"] == pytest.approx(expect)
    assert m["attitude"]["roll"]["rmse_deg"] is not None     # the good part is still analysed


def test_intact_log_reports_complete(shared_dir):
    log = load_log(shared_dir / "data" / "logs" / NEW)
    assert log.integrity.ok and log.integrity.notes == []


def test_zero_padding_after_the_data(tmp_path, ulog_bytes):
    pad = tmp_path / "padded.ulg"
    pad.write_bytes(ulog_bytes + bytes(4096))
    log = load_log(pad)
    assert not log.integrity.ok
    assert any("invalid message" in n and "4096 of" in n for n in log.integrity.notes)


def test_timestamps_going_backwards(tmp_path, ulog_bytes):
    buf = bytearray(ulog_bytes)
    att = _subscriptions(ulog_bytes)["vehicle_attitude"]
    msgs = _data_of(ulog_bytes, att)
    pos, _ = msgs[len(msgs) // 2]
    (ts,) = struct.unpack_from("<Q", buf, pos + 5)
    struct.pack_into("<Q", buf, pos + 5, ts - 5_000_000)      # 5 s back in time
    bad = tmp_path / "backwards.ulg"
    bad.write_bytes(bytes(buf))
    log = load_log(bad)
    assert log.integrity.corrupt
    note = [n for n in log.integrity.notes if "backwards" in n]
    assert note and "vehicle_attitude" in note[0]
    t0 = ULog(str(bad), ["vehicle_attitude"]).start_timestamp
    prev = struct.unpack_from("<Q", buf, msgs[len(msgs) // 2 - 1][0] + 5)[0]
    assert log.integrity.good_until_s == pytest.approx((prev - t0) / 1e6, abs=1e-6)


def test_topic_disappearing(tmp_path, ulog_bytes):
    att = _subscriptions(ulog_bytes)["vehicle_attitude"]
    msgs = _data_of(ulog_bytes, att)
    keep_until = msgs[len(msgs) // 3][0]
    drop = {pos for pos, _ in msgs if pos > keep_until}
    out = bytearray(ulog_bytes[:16])
    for pos, size, _typ in _messages(ulog_bytes):
        if pos not in drop:
            out += ulog_bytes[pos:pos + 3 + size]
    bad = tmp_path / "gone.ulg"
    bad.write_bytes(bytes(out))
    log = load_log(bad)
    t0 = ULog(str(bad), ["vehicle_attitude"]).start_timestamp
    last = (struct.unpack_from("<Q", ulog_bytes, keep_until + 5)[0] - t0) / 1e6
    assert any(f"topic vehicle_attitude stops at {last:.3f} s" in n
               for n in log.integrity.notes)
    assert log.integrity.good_until_s == pytest.approx(last, abs=1e-6)


def test_garbage_in_the_middle_sets_the_corruption_flag(tmp_path, ulog_bytes):
    buf = bytearray(ulog_bytes)
    mid = len(buf) // 2
    buf[mid:mid + 300] = b"\xff" * 300
    bad = tmp_path / "garbage.ulg"
    bad.write_bytes(bytes(buf))
    assert ULog(str(bad)).file_corruption
    log = load_log(bad)
    assert log.integrity.corrupt
    assert any("corruption" in n or "invalid" in n for n in log.integrity.notes)


def test_truncated_tlog(tmp_path, shared_dir):
    raw = (shared_dir / "data" / "logs" / "mavlink_log__tlog_data_0.tlog").read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(raw[: len(raw) // 2 + 5])
    log = load_log(cut)
    assert log.integrity.truncated
    # the good part ends at the last complete record's timestamp
    pos, last = 0, None
    while pos + 10 <= len(raw) // 2 + 5:
        n = 8 + (8 + raw[pos + 9] if raw[pos + 8] == 0xFE else 12 + raw[pos + 9])
        if pos + n > len(raw) // 2 + 5:
            break
        last = struct.unpack_from(">Q", raw, pos)[0] / 1e6
        pos += n
    first = struct.unpack_from(">Q", raw, 0)[0] / 1e6
    assert log.integrity.good_until_s == pytest.approx(last - first, abs=1e-3)


@pytest.mark.parametrize("content, message", [
    (b"", "empty file"),
    (b"time,roll\n0,1\n", "not a flight log"),
    (b"ULog\x01\x12\x35\x01" + bytes(20), "holds no logged data"),
])
def test_bad_files_exit_2_with_a_clear_message(tmp_path, capsys, content, message):
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(content)
    assert main(["log", "report", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and message in err and "Traceback" not in err
    assert main(["log", "info", str(bad)]) == 2


def test_batch_goes_on_past_a_bad_file(tmp_path, shared_dir, capsys):
    bad = tmp_path / "broken.tlog"
    bad.write_text("nothing here")
    good = shared_dir / "data" / "logs" / "mavlink_log__tlog_data_0.tlog"
    out = tmp_path / "batch"
    assert main(["log", "report", str(bad), str(good), "--out", str(out), "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "broken.tlog" in err and "not a flight log" in err
    assert (out / "mavlink_log__tlog_data_0_tlog" / "report.html").is_file()
    index = json.loads((out / "metrics.json").read_text())["logs"]
    assert [e["error"] is None for e in index] == [False, True]


def test_unfinished_recording_is_reported_truncated(tmp_path):
    from tiltquad_px4.recording import Recorder

    path = tmp_path / "run.mcap"
    rec = Recorder(path, metadata={"vehicle": "aliv3"}, chunk_size=1024)
    for i in range(3000):
        t = i * 0.01
        rec.write("/estimate/state", t, {"roll": 0.01 * np.sin(t), "pitch": 0.0, "yaw": 0.0})
        rec.write("/reference", t, {"roll": 0.0, "pitch": 0.0, "yaw": 0.0})
    rec.flush()                                  # never closed: as if the process was killed
    log = load_log(path)
    assert log.integrity.truncated
    assert log.integrity.good_until_s == pytest.approx(29.99)


@pytest.mark.parametrize("name", [NEW, "mavlink_log__tlog_data_0.tlog", "rosbag2__talker.mcap"])
def test_random_damage_never_crashes(tmp_path, shared_dir, name):
    """Cuts, inserted garbage and deleted stretches: a report or a UserError, nothing else."""
    from tiltquad_px4.errors import UserError
    from tiltquad_px4.logs.analysis import analyse
    from tiltquad_px4.logs.report import render_report

    raw = (shared_dir / "data" / "logs" / name).read_bytes()
    rng = np.random.default_rng(7)
    outcomes = {"report": 0, "user error": 0}
    for k in range(12):
        b = bytearray(raw)
        p = int(rng.integers(0, len(b)))
        if k % 3 == 0:
            b = b[:p]
        elif k % 3 == 1:
            b[p:p] = rng.integers(0, 256, size=int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
        else:
            del b[p:p + int(rng.integers(1, 400))]
        path = tmp_path / f"damaged{k}{name[name.rindex('.'):]}"
        path.write_bytes(bytes(b))
        try:
            log = load_log(path)
            render_report(log, analyse(log), plots=False)
            outcomes["report"] += 1
            if k % 3 == 0:                  # a cut file is always recognised as damaged
                assert log.integrity.truncated, (name, p)
        except UserError as exc:
            assert str(path) in str(exc)
            outcomes["user error"] += 1
    assert outcomes["report"] > 0
