"""sim campaign end to end: results.parquet, summary.html, replay by sim run bit for bit,
Ctrl-C (a real SIGINT), and Dask (a real scheduler and two workers on 127.0.0.1)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tiltquad_px4.campaign import load_campaign
from tiltquad_px4.campaign.engine import EngineSpec, flatten, run_chunk
from tiltquad_px4.campaign.summary import replay_command, write_worst_scenario
from tiltquad_px4.cli import main
from tiltquad_px4.model.vehicle import load_vehicle, vehicle_to_dict

DATA = Path(__file__).resolve().parent / "data" / "campaign"
QUICK = DATA / "quick.toml"
BIN = Path(sys.executable).parent


def _cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def _table(path: Path) -> list[dict]:
    return pq.read_table(path).to_pylist()


def _same(a: list[dict], b: list[dict], skip: tuple[str, ...] = ()) -> None:
    """Row by row equal, bit for bit (NaN equal to NaN)."""
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        keys = set(ra) - set(skip)
        assert keys == set(rb) - set(skip)
        for k in keys:
            x, y = ra[k], rb[k]
            if isinstance(x, float) and math.isnan(x):
                assert isinstance(y, float) and math.isnan(y), k
            else:
                assert x == y, (k, x, y)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("campaign") / "local"
    code, stdout, err = _cli("sim", "campaign", str(QUICK), "--out", str(out), "--no-progress",
                             "--engine", "sequential")
    assert code == 0, err
    assert "pass rate" in stdout and "results.parquet (4 rows)" in stdout
    return out


def test_results_have_a_row_per_sample_with_parameters_metrics_and_verdicts(local_run):
    rows = _table(local_run / "results.parquet")
    assert [r["sample"] for r in rows] == [0, 1, 2, 3]
    c = load_campaign(QUICK)
    for r in rows:
        assert r["scenario"].endswith("roll-step.toml") and r["engine"] == "sequential"
        assert {"param.mass", "param.motors.*.time_constant", "param.noise_scale"} <= set(r)
        assert 0.95 * 1.903 <= r["param.mass"] <= 1.05 * 1.903
        assert r["metric.step0.roll.settling_time_s"] > 0 and "metric.drift_m" in r
        assert r["pass"] == all(r[f"pass.{n}"] for n in c.criteria_for(r["scenario"]).names())
        assert r["worst_margin"] == max(r[k] for k in r if k.startswith("margin."))
    html = (local_run / "summary.html").read_text()
    assert "Pass rate." in html and "Wilson interval" in html and "Sensitivity" in html
    assert "tiltquad-px4 sim run" in html and 'data-figure="histograms"' in html
    names = {p.name for p in (local_run / "worst").iterdir()}
    assert {f"sample-{i}.toml" for i in range(4)} | {"design.toml"} <= names
    assert not (local_run / "parts").exists()


def test_worst_sample_replays_bit_for_bit_with_sim_run(local_run, tmp_path):
    rows = _table(local_run / "results.parquet")
    worst = max(rows, key=lambda r: r["worst_margin"])
    spec = EngineSpec(load_campaign(QUICK), "sequential", vehicle_to_dict(load_vehicle("aliv3")))
    vehicle = local_run / "worst" / f"sample-{worst['sample']}.toml"
    (tmp_path / "worst").mkdir()
    scenario = write_worst_scenario(spec, tmp_path, worst, worst["scenario"])
    words = shlex.split(replay_command(spec, worst, scenario, vehicle,
                                       local_run / "worst" / "design.toml"))
    assert f"{worst['sample']}" in (local_run / "summary.html").read_text()
    assert words[:3] == ["tiltquad-px4", "sim", "run"]
    out = tmp_path / "replay"
    words[words.index("--out") + 1] = str(out)
    code, _, err = _cli(*words[1:], "--no-plots")
    assert code == 0, err
    replay = flatten(json.loads((out / "metrics.json").read_text()))
    for k, v in replay.items():
        assert k in worst, k
        assert v == worst[k] or (isinstance(v, float) and math.isnan(v) and math.isnan(worst[k])
                                 ), (k, v, worst[k])


def test_a_sample_gives_the_same_row_in_any_chunk():
    spec = EngineSpec(load_campaign(QUICK), "sequential", vehicle_to_dict(load_vehicle("aliv3")))
    _same(run_chunk(spec, [2]), run_chunk(spec, [1, 2])[1:])


def test_ctrl_c_keeps_every_finished_sample(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([str(BIN / "tiltquad-px4"), "sim", "campaign", str(QUICK), "--out",
                             str(out), "--samples", "40", "--no-progress", "--engine",
                             "sequential"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not list((out / "parts").glob("part-*.parquet")):
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    rows = _table(out / "results.parquet")
    samples = [r["sample"] for r in rows]
    assert len(samples) >= 2 and samples == list(range(len(samples)))  # first ones, in order
    assert len(samples) < 40
    assert "Interrupted." in (out / "summary.html").read_text()
    assert not (out / "parts").exists() and "Traceback" not in err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def dask_cluster():
    """A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1."""
    from dask.distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        time.sleep(1.0)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", address, "--nthreads", "1", "--host", "127.0.0.1",
                 "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_on_a_dask_cluster_the_results_equal_the_local_run(local_run, dask_cluster, tmp_path):
    out = tmp_path / "dask"
    code, _, err = _cli("sim", "campaign", str(QUICK), "--out", str(out), "--scheduler",
                        dask_cluster, "--no-progress", "--engine", "sequential")
    assert code == 0, err
    assert f"the Dask scheduler at {dask_cluster} (2 workers)" in err
    _same(_table(out / "results.parquet"), _table(local_run / "results.parquet"))


def test_unreachable_scheduler_exit_2_nothing_written(tmp_path):
    out = tmp_path / "never"
    t0 = time.monotonic()
    code, _, err = _cli("sim", "campaign", str(QUICK), "--out", str(out), "--scheduler",
                        f"tcp://127.0.0.1:{_free_port()}", "--no-progress")
    assert code == 2 and "cannot reach the Dask scheduler" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    assert time.monotonic() - t0 < 40


def test_malformed_scheduler_address_is_refused(tmp_path):
    code, _, err = _cli("sim", "campaign", str(QUICK), "--out", str(tmp_path / "o"),
                        "--scheduler", "127.0.0.1", "--no-progress")
    assert code == 2 and "tcp://HOST:PORT" in err and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_fleet_log_report_on_dask_equals_the_local_batch(shared_dir, dask_cluster, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("pyulog__sample_log_small.ulg", "mavlink_log__tlog_data_0.tlog"):
        os.symlink(shared_dir / "data" / "logs" / name, logs / name)
    local, remote = tmp_path / "local", tmp_path / "remote"
    assert _cli("log", "report", str(logs), "--out", str(local), "--no-plots")[0] == 0
    code, _, err = _cli("log", "report", str(logs), "--out", str(remote), "--no-plots",
                        "--scheduler", dask_cluster)
    assert code == 0, err
    a, b = _table(local / "summary.parquet"), _table(remote / "summary.parquet")
    assert len(a) == 2 and {r["log"] for r in a} == {"pyulog__sample_log_small_ulg",
                                                     "mavlink_log__tlog_data_0_tlog"}
    _same(sorted(a, key=lambda r: r["log"]), sorted(b, key=lambda r: r["log"]))
    assert (remote / "index.html").is_file()
    assert (remote / "pyulog__sample_log_small_ulg" / "report.html").is_file()


@pytest.mark.slow
def test_a_local_dask_cluster_gives_the_local_rows(local_run, tmp_path):
    out = tmp_path / "workers"
    code, _, err = _cli("sim", "campaign", str(QUICK), "--out", str(out), "--workers", "2",
                        "--no-progress", "--engine", "sequential")
    assert code == 0, err
    assert "a local Dask cluster of 2 processes" in err
    _same(_table(out / "results.parquet"), _table(local_run / "results.parquet"))


def test_batch_engine_rows_agree_with_the_sequential_engine(local_run, tmp_path):
    """The batched closed loop flies the same samples as the single-run path: the same
    seeds and drawn parameters, every metric of the single run (core tilt, saturation and box
    from the batch's traces included) and the same verdicts."""
    out = tmp_path / "batch"
    code, _, err = _cli("sim", "campaign", str(QUICK), "--out", str(out), "--engine", "batch",
                        "--no-progress")
    assert code == 0, err
    seq, bat = _table(local_run / "results.parquet"), _table(out / "results.parquet")
    assert [r["sample"] for r in bat] == [r["sample"] for r in seq]
    for a, b in zip(seq, bat):
        assert b["engine"] == "batch" and b["seed"] == a["seed"]
        assert {k: v for k, v in a.items() if k.startswith("param.")} == \
            {k: v for k, v in b.items() if k.startswith("param.")}
        for k, v in a.items():
            if k.startswith(("metric.", "margin.")) and isinstance(v, float) and \
                    "wall_time" not in k and "real_time" not in k:
                assert k in b, k
                if math.isnan(v):
                    assert math.isnan(b[k]), k
                else:
                    assert b[k] == pytest.approx(v, rel=1e-6, abs=1e-6), (k, v, b[k])
        assert {k: v for k, v in a.items() if k.startswith("pass")} == \
            {k: v for k, v in b.items() if k.startswith("pass")}
