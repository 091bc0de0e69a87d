"""Command-line behaviour of ``sitl bridge`` / ``sitl run``: user mistakes give a clear
message and exit status 2, never a traceback."""

from __future__ import annotations

import socket

from tests.px4_standin.harness import fake_build, sitl_run
from tiltquad_px4.cli import main


def test_sitl_run_user_errors(tmp_path):
    r = sitl_run(tmp_path, "--px4", str(tmp_path / "nowhere"))
    assert r.returncode == 2 and "--px4" in r.stderr and "Traceback" not in r.stderr
    build = fake_build(tmp_path / "build")
    bad = tmp_path / "aliv3.txt"
    bad.write_text("param set-default PWM_MAIN_FUNC1 101\n")
    r = sitl_run(tmp_path, "--px4", str(build), "--airframe", str(bad))
    assert r.returncode == 2 and "NNNNN_model" in r.stderr
    r = sitl_run(tmp_path, "--px4", str(build), "--maneuver", "loop")
    assert r.returncode == 2 and "invalid choice" in r.stderr
    # no --airframe: the vehicle's airframe is to be generated, so a bad vehicle is refused
    # before anything starts (no namespace, no PX4)
    r = sitl_run(tmp_path, "--px4", str(build), "--vehicle", "nosuch", "--out", "o")
    assert r.returncode == 2 and r.stderr.splitlines() == [
        "tiltquad-px4: error: nosuch: no such vehicle file, and not a built-in vehicle (aliv3)"]


def test_bridge_rejects_a_negative_gps_correlation_time(capsys):
    assert main(["sitl", "bridge", "--gps-correlation-time", "-5", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "gps_correlation_time_s" in err and ">= 0" in err and "Traceback" not in err



def test_bridge_port_in_use_exits_2(tmp_path, capsys):
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen(1)
    try:
        port = holder.getsockname()[1]
        code = main(["sitl", "bridge", "--port", str(port), "--no-record"])
    finally:
        holder.close()
    assert code == 2
    assert f"127.0.0.1:{port}: TCP port already in use" in capsys.readouterr().err


def test_bridge_bad_options_exit_2(tmp_path, capsys):
    assert main(["sitl", "bridge", "--home", "95,0", "--no-record"]) == 2
    assert "latitude 95" in capsys.readouterr().err
    assert main(["sitl", "bridge", "--rate", "300", "--no-record"]) == 2
    assert "whole number of plant steps" in capsys.readouterr().err
    assert main(["sitl", "bridge", "--channel-map", "0,1", "--no-record"]) == 2
    assert "needs 8 channels" in capsys.readouterr().err
    assert main(["sitl", "bridge", "--airframe", str(tmp_path / "none"), "--no-record"]) == 2
    assert "cannot read airframe" in capsys.readouterr().err


def test_ctrl_c_closes_the_recording(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.px4_standin.harness import REPO, FakePx4
    from tiltquad_px4.recording import read_recording

    ready = tmp_path / "ready"
    rec = tmp_path / "r.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "tiltquad_px4", "sitl", "bridge", "--port",
                             "0", "--record", str(rec), "--ready-file", str(ready),
                             "--speed", "0"], env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not ready.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    port = int(ready.read_text().strip().rsplit(":", 1)[1])
    px4 = FakePx4(port)
    for _ in range(200):
        assert px4.recv_type("HIL_SENSOR", 5.0) is not None
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    px4.close()
    assert proc.returncode == 130 and "interrupted" in err
    assert "Traceback" not in err
    r = read_recording(rec)
    assert len(r["/truth/state"]["t"]) >= 190          # all but the step being written


def test_px4_that_dies_fails_fast_and_cleanly(tmp_path):
    import time

    build = fake_build(tmp_path / "build")
    (build / "bin" / "px4").unlink()
    (build / "bin" / "px4").write_text("#!/bin/sh\necho 'broken build' >&2\nexit 3\n")
    (build / "bin" / "px4").chmod(0o755)
    t0 = time.monotonic()
    r = sitl_run(tmp_path, "--px4", str(build), "--out", str(tmp_path / "out"),
                 "--client", "pymavlink", "--no-netns", "--instance", "7")
    assert r.returncode == 1 and time.monotonic() - t0 < 30
    assert "PX4 exited" in r.stderr
    assert "broken build" in (tmp_path / "out" / "px4-console.log").read_text()
    assert (tmp_path / "out" / "run.json").exists()
