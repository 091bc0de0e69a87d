"""Test helpers: the bridge in a thread, a scripted minimal PX4 client, the stand-in process."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from sitl_bridge import Bridge  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
STANDIN_BIN = Path(__file__).resolve().parent / "bin" / "px4"


class BridgeThread:
    """A :class:`Bridge` listening on an ephemeral 127.0.0.1 port, served in a thread."""

    def __init__(self, vehicle, config, output_map=None, plant_factory=None,
                 accept_timeout_s: float = 20.0) -> None:
        self.messages: list[str] = []
        self.bridge = Bridge(vehicle, config, output_map, progress=self.messages.append,
                             plant_factory=plant_factory)
        self.host, self.port = self.bridge.listen()
        self.error: BaseException | None = None
        self.sessions = []
        self._thread = threading.Thread(target=self._run, args=(accept_timeout_s,), daemon=True)
        self._thread.start()

    def _run(self, timeout: float) -> None:
        try:
            self.sessions = self.bridge.serve(accept_timeout_s=timeout)
        except BaseException as exc:        # noqa: BLE001 - reported to the test
            self.error = exc
            self.sessions = self.bridge.sessions

    def join(self, timeout_s: float = 30.0) -> None:
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), "bridge thread did not finish"


class FakePx4:
    """PX4's side of the link written out by hand for protocol tests (pymavlink, TCP client)."""

    def __init__(self, port: int, system_id: int = 1, handshake: bool = True) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.pending: list = []
        if handshake:
            self.send(self.mav.heartbeat_encode(0, 12, 0, 0, 0))
            self.send(self.mav.command_long_encode(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0))

    def send(self, msg) -> None:
        self.sock.sendall(msg.pack(self.mav) if hasattr(msg, "pack") else msg)

    def raw(self, data: bytes) -> bool:
        """Send bytes; False when the bridge has already closed the connection."""
        try:
            self.sock.sendall(data)
        except (BrokenPipeError, ConnectionResetError):
            return False
        return True

    def recv(self, timeout_s: float = 2.0):
        """Next message (None on timeout or EOF)."""
        deadline = time.monotonic() + timeout_s
        while not self.pending:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                return None
            if not data:
                return None
            self.pending.extend(m for m in (self.mav.parse_buffer(data) or [])
                                if m.get_msgId() >= 0)
        return self.pending.pop(0)

    def recv_type(self, kind: str, timeout_s: float = 2.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.recv(deadline - time.monotonic())
            if m is None:
                return None
            if m.get_type() == kind:
                return m
        return None

    def sensor_messages(self, timeout_s: float = 2.0):
        """Each HIL_SENSOR as it comes, until none arrives within ``timeout_s``."""
        while (m := self.recv_type("HIL_SENSOR", timeout_s)) is not None:
            yield m

    def controls(self, time_usec: int, controls, armed: bool = True, system_id=None):
        mav = self.mav if system_id is None else mavlink2.MAVLink(None, srcSystem=system_id)
        return mav.hil_actuator_controls_encode(int(time_usec), [float(c) for c in controls],
                                                0x81 if armed else 0x01, 1).pack(mav)

    def close(self) -> None:
        self.sock.close()


def standin_env(port: int, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update({"PX4_STANDIN_SIM_PORT": str(port), "PX4_STANDIN_PYTHON": sys.executable,
                "PX4_STANDIN_UDP_OFFSET": str(20000 + port % 20000)})
    env.update(extra)
    return env


def start_standin(port: int, workdir: Path, **extra: str) -> subprocess.Popen:
    """The stand-in ``px4`` against a bridge on ``port`` (its own working folder)."""
    (workdir / "etc" / "init.d-posix").mkdir(parents=True, exist_ok=True)
    (workdir / "etc" / "init.d-posix" / "rcS").write_text("# stand-in startup\n")
    return subprocess.Popen([str(STANDIN_BIN), "-d", "-w", str(workdir)],
                            env=standin_env(port, **extra), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def fake_build(root: Path) -> Path:
    """A SITL build folder layout whose bin/px4 is the stand-in."""
    (root / "bin").mkdir(parents=True)
    (root / "bin" / "px4").symlink_to(STANDIN_BIN)
    (root / "etc" / "init.d-posix" / "airframes").mkdir(parents=True)
    (root / "etc" / "init.d-posix" / "rcS").write_text("# stand-in startup script\n")
    return root


def sitl_run(tmp_path: Path, *args: str, timeout: float = 120.0):
    env = dict(os.environ, PYTHONPATH=str(REPO), PX4_STANDIN_PYTHON=sys.executable)
    return subprocess.run([sys.executable, "-m", "tiltquad_px4", "sitl", "run", *args],
                          cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=timeout)


class SitlRunProcess:
    """``tiltquad-px4 sitl run ARGS`` in ``cwd``, its stderr read line by line in a thread
    (each line with the ``time.monotonic()`` it arrived at)."""

    def __init__(self, cwd: Path, *args: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(REPO), PX4_STANDIN_PYTHON=sys.executable)
        self.started = time.monotonic()
        self.proc = subprocess.Popen([sys.executable, "-m", "tiltquad_px4", "sitl", "run",
                                      *args], cwd=cwd, env=env, stderr=subprocess.PIPE,
                                     text=True)
        self.lines: list[tuple[float, str]] = []
        self._new = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            with self._new:
                self.lines.append((time.monotonic(), line.rstrip("\n")))
                self._new.notify_all()

    def wait_for(self, text: str, timeout_s: float) -> str:
        """The first stderr line containing ``text`` (AssertionError after ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        with self._new:
            while True:
                hit = next((ln for _, ln in self.lines if text in ln), None)
                if hit is not None:
                    return hit
                left = deadline - time.monotonic()
                if left <= 0 or not self._reader.is_alive():
                    raise AssertionError(f"no {text!r} in sitl run's output:\n{self.stderr}")
                self._new.wait(min(left, 0.5))

    def wait(self, timeout_s: float) -> int:
        code = self.proc.wait(timeout_s)
        self._reader.join(10.0)
        return code

    @property
    def stderr(self) -> str:
        return "\n".join(ln for _, ln in self.lines)
