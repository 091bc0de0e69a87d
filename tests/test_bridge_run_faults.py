"""``sitl run`` when PX4 fails: killed mid-flight, a start-up script that fails, a run past
``--timeout``.  The PX4 TEST STAND-IN is ``bin/px4`` of a SITL build folder; everything
runs over real TCP/UDP on 127.0.0.1 (in a private network namespace where one can be made).
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

from tests.px4_standin.harness import REPO, SitlRunProcess, fake_build, sitl_run
from tiltquad_px4.recording import read_recording

MODERN = REPO / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3"


def listed_files_exist(run: dict) -> None:
    assert run["files"] and all(Path(f).exists() for f in run["files"])
    for key in ("mcap", "report"):
        assert run[key] is None or Path(run[key]).exists()
    assert all(Path(f).exists() for f in run["ulog"])


def test_px4_killed_mid_flight_stops_the_run_within_2_s(tmp_path):
    """SIGKILL to PX4 while it hovers: the run ends within 2 s (it waited out --timeout),
    says PX4 died with its exit status and console, exits 1 and keeps the recording."""
    build = fake_build(tmp_path / "build")
    out = tmp_path / "out"
    run = SitlRunProcess(tmp_path, "--px4", str(build), "--airframe", str(MODERN),
                         "--maneuver", "hover", "--out", str(out), "--client", "pymavlink",
                         "--timeout", "90")
    pid = int(re.search(r"PX4 started \(pid (\d+)\)", run.wait_for("PX4 started", 60))[1])
    run.wait_for("hovering", 90)
    time.sleep(1.0)                                 # airborne, a second into the hover
    os.kill(pid, signal.SIGKILL)
    killed = time.monotonic()
    code = run.wait(30)
    stop_s = time.monotonic() - killed
    print(f"sitl run stopped {stop_s:.2f} s after PX4 was killed")
    assert code == 1 and stop_s < 2.0, run.stderr
    assert "sitl: PX4 died mid-flight (killed by SIGKILL)" in run.stderr
    assert "sitl:   PX4 console: INFO  [px4-standin] Takeoff done: holding" in run.stderr
    assert "wall-clock limit" not in run.stderr and "Traceback" not in run.stderr
    record = json.loads((out / "run.json").read_text())
    assert record["exit_code"] == 1 and record["px4_exit"] == "killed by SIGKILL"
    assert record["outcome"] == "PX4 died mid-flight (killed by SIGKILL)"
    assert record["flight"] is None and record["report"] is None
    listed_files_exist(record)
    assert record["bridge"][0]["end_reason"] == "PX4 disconnected"
    truth = read_recording(out / "bridge.mcap")["/truth/state"]     # closed, readable
    assert (-truth["z"]).max() > 1.5                 # it was flying when PX4 died
    assert abs(truth["t"][-1] - record["bridge"][0]["sim_time_s"]) < 0.01


def test_a_failing_startup_script_is_reported_with_its_errors(tmp_path):
    """PX4 whose rcS fails prints its error and exits 1: the run says PX4 failed to start,
    shows the console's error lines and lists only files that were written (no MCAP: PX4
    never connected to the bridge)."""
    build = fake_build(tmp_path / "build")
    px4 = build / "bin" / "px4"
    px4.unlink()
    px4.write_text("#!/bin/sh\n"
                   "echo 'INFO  [px4] startup script: /bin/sh etc/init.d-posix/rcS 0'\n"
                   "echo 'ERROR [init] rcS: line 12: param: unknown parameter SYS_FOO' >&2\n"
                   "echo 'ERROR [px4] Startup script returned with return value: 256'\n"
                   "exit 1\n")
    px4.chmod(0o755)
    out = tmp_path / "out"
    t0 = time.monotonic()
    r = sitl_run(tmp_path, "--px4", str(build), "--out", str(out), "--client", "pymavlink")
    assert r.returncode == 1 and time.monotonic() - t0 < 30, r.stderr
    err = r.stderr
    assert "sitl: PX4 failed to start (exit status 1 before its MAVLink API link came up)" \
        in err
    assert "PX4 console: ERROR [init] rcS: line 12: param: unknown parameter SYS_FOO" in err
    assert "PX4 console: ERROR [px4] Startup script returned with return value: 256" in err
    assert "interrupted" not in err and "Traceback" not in err
    assert "bridge.mcap" not in err and "MCAP: none written" in err
    record = json.loads((out / "run.json").read_text())
    assert record["mcap"] is None and record["ulog"] == [] and record["exit_code"] == 1
    assert record["px4_exit"] == "exit status 1"
    assert not any("bridge.mcap" in f for f in record["files"])
    listed_files_exist(record)
    assert str(out / "px4-console.log") in record["files"]


def test_timeout_caps_the_whole_run(tmp_path):
    """--timeout 12 ends a flight that needs about 40 s of wall time after at most 12 s,
    stopping PX4 and the bridge included (the process' own start-up is outside it)."""
    build = fake_build(tmp_path / "build")
    out = tmp_path / "out"
    t0 = time.monotonic()
    r = sitl_run(tmp_path, "--px4", str(build), "--airframe", str(MODERN), "--maneuver",
                 "flight-test", "--out", str(out), "--client", "pymavlink", "--timeout", "12")
    elapsed = time.monotonic() - t0
    record = json.loads((out / "run.json").read_text())
    print(f"--timeout 12: the run took {record['wall_time_s']:.2f} s ({elapsed:.2f} s with "
          f"Python's start-up)")
    assert r.returncode == 1, r.stderr
    assert record["outcome"].startswith("wall-clock limit (--timeout) reached")
    assert f"sitl: {record['outcome']}" in r.stderr
    assert record["wall_time_s"] <= 12.0
    assert elapsed <= 12.0 + 3.0, elapsed                     # + Python's start-up
    listed_files_exist(record)
    assert record["bridge"][0]["end_reason"] == "PX4 disconnected"
    read_recording(out / "bridge.mcap")


def test_console_tail_drops_px4_colour_codes(tmp_path):
    """PX4 colours its console (px4_log.cpp writes ANSI SGR codes); the tail shows plain text."""
    from sitl_bridge.run import console_tail

    log = tmp_path / "px4-console.log"
    log.write_text("INFO  [commander] \x1b[32mReady for takeoff!\x1b[0m\n\n"
                   "\x1b[1;31mERROR [simulator] failed\x1b[0m\n")
    assert console_tail(log) == ["INFO  [commander] Ready for takeoff!",
                                 "ERROR [simulator] failed"]
    assert console_tail(log, errors=True) == ["ERROR [simulator] failed"]


def test_a_failed_flight_from_a_relative_build_path_is_one_outcome(tmp_path):
    """``--px4`` relative to the current folder; outputs swapped with the servos
    (``--channel-map``): the motors never lift the vehicle, the take-off fails on its
    simulated-time bound.  The run says so once, exits 1, and does not also say it was
    interrupted."""
    fake_build(tmp_path / "rel" / "build")
    r = sitl_run(tmp_path, "--px4", "rel/build", "--airframe", str(MODERN), "--maneuver",
                 "hover", "--out", "o", "--client", "pymavlink", "--no-netns", "--no-report",
                 "--channel-map", "4,5,6,7,0,1,2,3", "--timeout", "90")
    assert r.returncode == 1, r.stderr
    record = json.loads((tmp_path / "o" / "run.json").read_text())
    assert record["outcome"].startswith("flight failed: take-off: not within")
    assert record["px4"] == str(tmp_path / "rel" / "build" / "bin" / "px4")
    assert r.stderr.count("flight failed") == 1
    assert "interrupted" not in r.stderr and "Traceback" not in r.stderr
    assert record["files"] and all((tmp_path / f).is_file() for f in record["files"])
