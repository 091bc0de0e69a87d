"""Command-line behaviour of ``sitl bridge`` / ``sitl run``: user mistakes give a clear
message and exit status 2, never a traceback."""

from __future__ import annotations

import os
import socket

import pytest

from tests.px4_standin.harness import REPO, fake_build, sitl_run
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


def test_help_names_the_files_and_when_simulated_time_starts(capsys):
    with pytest.raises(SystemExit):
        main(["sitl", "run", "--help"])
    out = capsys.readouterr().out
    assert "DIR.ulg          PX4's ULog" in out and "run.json" in out
    assert "--timeout caps the whole run" in out
    with pytest.raises(SystemExit):
        main(["sitl", "bridge", "--help"])
    assert "simulated time starts when PX4 connects" in " ".join(capsys.readouterr().out.split())


def exit_status(argv: list[str]) -> int:
    """``main(argv)``'s exit status, a refusal by argparse (SystemExit) included."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_bridge_rejects_a_negative_gps_correlation_time(capsys):
    assert exit_status(["sitl", "bridge", "--gps-correlation-time", "-5", "--port", "0"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "tiltquad-px4 sitl bridge: error: argument --gps-correlation-time: expected a number "
        ">= 0, got '-5' (see tiltquad-px4 sitl bridge --help)"]


@pytest.mark.parametrize("option", ["--rate", "--duration"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0", "-4"])
def test_bridge_refuses_bad_numbers_at_start(option, value, capsys):
    """Refused before listening (an accepted value would wait 1 s for PX4 and exit 1)."""
    code = exit_status(["sitl", "bridge", f"{option}={value}", "--port", "0", "--no-record",
                        "--accept-timeout", "1"])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"tiltquad-px4 sitl bridge: error: argument {option}: ")
    want = {"--rate": "a number >= 1 and <= 10000", "--duration": "a number > 0 and <= 1e+06"}
    assert ("is not a finite number" if "n" in value else f"expected {want[option]}, got") \
        in err[0]


def test_bridge_refuses_a_binary_airframe_and_an_unwritable_recording(tmp_path, capsys):
    blob = tmp_path / "22100_blob"
    blob.write_bytes(bytes(range(256)) * 4)
    assert main(["sitl", "bridge", "--airframe", str(blob), "--port", "0", "--no-record",
                 "--accept-timeout", "1"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"tiltquad-px4: error: --airframe {blob}: not a text file (a PX4 airframe is a shell "
        f"script)"]
    missing = tmp_path / "no" / "such" / "r.mcap"
    assert main(["sitl", "bridge", "--record", str(missing), "--port", "0",
                 "--accept-timeout", "1"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"tiltquad-px4: error: --record {missing}: the folder {missing.parent} does not exist"]
    assert main(["sitl", "bridge", "--record", str(tmp_path), "--port", "0",
                 "--accept-timeout", "1"]) == 2
    assert "is a folder, not a file" in capsys.readouterr().err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_bridge_refuses_a_recording_in_a_read_only_folder(tmp_path, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        assert main(["sitl", "bridge", "--record", str(folder / "r.mcap"), "--port", "0",
                     "--accept-timeout", "1"]) == 2
    finally:
        folder.chmod(0o700)
    assert "is not writable" in capsys.readouterr().err


@pytest.mark.parametrize("words", [
    ["--rate", "nan"], ["--rate", "0"], ["--timeout", "nan"], ["--timeout", "-1"],
    ["--timeout", "inf"], ["--speed", "nan"], ["--stall-timeout", "0"],
    ["--plant-dt", "inf"], ["--home", "nan,0"]])
def test_sitl_run_refuses_bad_numbers_before_starting(tmp_path, words):
    build = fake_build(tmp_path / "build")
    r = sitl_run(tmp_path, "--px4", str(build), "--out", "o", *words)
    err = r.stderr.splitlines()
    assert r.returncode == 2 and len(err) == 1, r.stderr
    assert err[0].startswith(("tiltquad-px4: error: --", "tiltquad-px4 sitl run: error: "
                              f"argument {words[0]}: "))
    assert words[0] in err[0] or "latitude nan" in err[0]
    assert not (tmp_path / "o").exists()           # nothing started, nothing written


def test_sitl_run_refuses_a_binary_airframe_and_an_unwritable_out(tmp_path):
    build = fake_build(tmp_path / "build")
    blob = tmp_path / "22100_blob"
    blob.write_bytes(bytes(range(256)) * 4)
    r = sitl_run(tmp_path, "--px4", str(build), "--airframe", str(blob), "--out", "o")
    assert r.returncode == 2 and r.stderr.splitlines() == [
        f"tiltquad-px4: error: --airframe {blob}: not a text file (a PX4 airframe is a shell "
        f"script)"]
    (tmp_path / "file").write_text("")
    r = sitl_run(tmp_path, "--px4", str(build), "--out", "file/o")
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1
    assert r.stderr.startswith("tiltquad-px4: error: --out file/o: cannot create the folder")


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
    assert px4.recv_type("HIL_SENSOR", 60.0) is not None     # the plant's first step
    for _ in range(199):
        assert px4.recv_type("HIL_SENSOR", 5.0) is not None
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    px4.close()
    assert proc.returncode == 130 and "interrupted" in err
    assert "Traceback" not in err
    r = read_recording(rec)
    assert len(r["/truth/state"]["t"]) >= 190          # all but the step being written


@pytest.mark.parametrize("words, named", [
    (["--rate", "300"], "--rate (sensor_rate_hz): sensor period 3.33333 ms is not a whole "
                        "number of plant steps of 1 ms (--plant-dt)"),
    (["--plant-dt", "0.003"], "(--plant-dt)"),
    (["--channel-map", "0,1"], "--channel-map: needs 8 channels"),
    (["--seed", "-1"], "argument --seed: expected an integer >= 0 and <= 4294967295"),
    (["--mixer", "{readme}"], "README.md:"),
])
def test_sitl_run_checks_what_the_bridge_checks_before_starting(tmp_path, words, named):
    """What the bridge would refuse is refused by ``sitl run`` itself, naming the option or
    the file, before PX4, the bridge or the output folder exist."""
    build = fake_build(tmp_path / "build")
    words = [w.replace("{readme}", str(REPO / "README.md")) for w in words]
    r = sitl_run(tmp_path, "--px4", str(build), "--out", "o", "--no-netns", *words)
    err = r.stderr.splitlines()
    assert r.returncode == 2 and len(err) == 1 and named in err[0], r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("host", ["a b", "", "\u00e9\u00e9", "x" * 300])
def test_bridge_refuses_a_host_that_is_no_address(host, capsys):
    code = exit_status(["sitl", "bridge", "--host", host, "--port", "0", "--no-record",
                        "--accept-timeout", "0.1"])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("tiltquad-px4: error: --host"), err
