"""Run PX4 SITL against the bridge and fly a manoeuvre (``tiltquad-px4 sitl run``).

:func:`prepare_workdir` lays out a private working folder for PX4: an ``etc/`` whose entries
link to the build's ``etc/`` except ``init.d-posix/airframes/`` (and ``mixers/`` for a legacy
airframe), which additionally hold our generated airframe (and its mixer), so the build folder
is never modified.  :func:`px4_command` / :func:`px4_environment` give PX4's command line and
environment (PX4_SYS_AUTOSTART, PX4_SIM_MODEL, instance).  Network namespace helpers let the CLI
run everything where only loopback exists (PX4 binds its MAVLink UDP ports on 0.0.0.0).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from sitl_bridge.outputs import airframe_mixer, read_airframe
from tiltquad_px4.errors import UserError

__all__ = ["NETNS_ENV", "Airframe", "Px4Build", "collect_ulogs", "exit_status", "ulog_name",
           "netns_available", "netns_command", "prepare_workdir", "px4_command",
           "px4_environment", "stop_process", "wait_for_file"]

#: environment variable set inside the private network namespace
NETNS_ENV = "TILTQUAD_SITL_NETNS"
_AIRFRAME_NAME = re.compile(r"^(\d+)_([A-Za-z0-9_.-]+)$")


@dataclass(frozen=True)
class Px4Build:
    """A PX4 SITL build: the ``bin/px4`` executable and the build's ``etc`` folder."""

    binary: Path
    etc: Path

    @classmethod
    def locate(cls, path: str | Path) -> Px4Build:
        """From a build folder (``build/px4_sitl_default``) or its ``bin/px4``."""
        p = Path(path).expanduser()
        if not p.exists():
            raise UserError(f"--px4 {path}: no such file or folder")
        binary = Path(os.path.abspath(p / "bin" / "px4" if p.is_dir() else p))
        if not binary.is_file():
            raise UserError(f"--px4 {path}: no bin/px4 here; give a PX4 SITL build folder "
                            f"(e.g. PX4-Autopilot/build/px4_sitl_default) or its bin/px4")
        if not os.access(binary, os.X_OK):
            raise UserError(f"--px4 {binary}: not executable")
        etc = binary.parent.parent / "etc"
        if not (etc / "init.d-posix").is_dir():
            raise UserError(f"--px4 {path}: {etc}/init.d-posix is missing; is this a SITL build "
                            f"folder (make px4_sitl)?")
        return cls(binary, etc)

    @property
    def legacy(self) -> bool:
        """PX4 <= v1.13: the build carries mixer files (``etc/mixers/``); v1.14+ has none."""
        return (self.etc / "mixers").is_dir()


@dataclass(frozen=True)
class Airframe:
    """A PX4 airframe file ``NNNNN_name`` (number = SYS_AUTOSTART, name = PX4_SIM_MODEL)."""

    path: Path
    autostart: int
    model: str
    mixer: str | None          # legacy: the MIXER it sets

    @classmethod
    def read(cls, path: str | Path) -> Airframe:
        p = Path(path)
        if not p.is_file():
            raise UserError(f"--airframe {path}: no such file")
        m = _AIRFRAME_NAME.match(p.name)
        if not m:
            raise UserError(f"--airframe {p}: PX4 airframe files are named NNNNN_model "
                            f"(number = SYS_AUTOSTART), e.g. 22100_tiltquad_aliv3")
        return cls(p, int(m[1]), m[2], airframe_mixer(read_airframe(p)))


def prepare_workdir(build: Px4Build, airframe: Airframe | None, workdir: Path,
                    mixer_files: tuple[Path, ...] = ()) -> Path:
    """Lay out ``workdir/etc`` (links into the build, plus our airframe/mixer); returns it.

    A legacy airframe's ``MIXER`` file (``<MIXER>.main.mix``) is taken from ``mixer_files`` or
    from the airframe's folder and put in ``etc/mixers/`` where v1.13's rc.interface loads it.
    """
    etc = workdir / "etc"
    posix, frames, mixers = etc / "init.d-posix", etc / "init.d-posix" / "airframes", etc / "mixers"
    _link_entries(build.etc, etc, skip=("init.d-posix", "mixers"))
    _link_entries(build.etc / "init.d-posix", posix, skip=("airframes",))
    _link_entries(build.etc / "init.d-posix" / "airframes", frames)
    _link_entries(build.etc / "mixers", mixers)
    if airframe is not None:
        _copy_over(airframe.path, frames / airframe.path.name)
        # PX4's CMake lists airframes for the build; the runtime script looks the file up
        if airframe.mixer:
            given = {Path(m).name: Path(m) for m in mixer_files}
            for suffix in (".main.mix", ".aux.mix"):
                name = airframe.mixer + suffix
                mix = given.get(name, airframe.path.with_name(name))
                if mix.is_file():
                    _copy_over(mix, mixers / mix.name)
                elif suffix == ".main.mix":
                    raise UserError(f"--airframe {airframe.path}: sets MIXER {airframe.mixer} "
                                    f"but {mix} is missing (give it with --mixer or put it "
                                    f"next to the airframe)")
    return etc


def _link_entries(src: Path, dest: Path, skip: tuple[str, ...] = ()) -> None:
    """Make ``dest`` and link every entry of ``src`` (when it exists) into it but ``skip``."""
    dest.mkdir(parents=True)
    if src.is_dir():
        for entry in src.iterdir():
            if entry.name not in skip:
                (dest / entry.name).symlink_to(entry.resolve())


def _copy_over(src: Path, dest: Path) -> None:
    """Copy ``src`` to ``dest``, replacing what (or the link that) is there."""
    if dest.exists() or dest.is_symlink():
        dest.unlink()
    shutil.copyfile(src, dest)


def px4_command(build: Px4Build, workdir: Path, instance: int) -> list[str]:
    """PX4's command line: daemon mode, instance, working folder, startup script, data path."""
    return [str(build.binary), "-d", "-i", str(instance), "-w", str(workdir),
            "-s", "etc/init.d-posix/rcS", str(workdir / "etc")]


def px4_environment(airframe: Airframe | None, base: dict | None = None) -> dict[str, str]:
    """Environment for PX4: PX4_SYS_AUTOSTART / PX4_SIM_MODEL from the airframe."""
    env = dict(os.environ if base is None else base)
    if airframe is not None:
        env["PX4_SYS_AUTOSTART"] = str(airframe.autostart)
        env["PX4_SIM_MODEL"] = airframe.model
    return env


def netns_available() -> tuple[bool, list[str], str]:
    """Can we make a private network namespace? -> (ok, unshare prefix, reason if not)."""
    unshare = shutil.which("unshare")
    ip = shutil.which("ip")
    if unshare is None:
        return False, [], "the 'unshare' command is not installed (util-linux)"
    if ip is None:
        return False, [], "the 'ip' command is not installed (iproute2)"
    for prefix in ([unshare, "-n"], [unshare, "-r", "-n"]):
        try:
            r = subprocess.run(prefix + [ip, "link", "set", "lo", "up"], capture_output=True,
                               timeout=10)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return False, [], str(exc)
        if r.returncode == 0:
            return True, prefix, ""
        reason = (r.stderr.decode(errors="replace").strip().splitlines() or ["failed"])[-1]
    return False, [], f"unshare -n failed ({reason}); needs root or unprivileged user namespaces"


def netns_command(prefix: list[str], argv: list[str]) -> list[str]:
    """``argv`` run inside a new network namespace whose loopback is up."""
    return prefix + ["sh", "-c", 'ip link set lo up && exec "$@"', "sh"] + argv


def stop_process(proc: subprocess.Popen, name: str, timeout_s: float = 10.0,
                 progress=None, first: signal.Signals = signal.SIGINT) -> int | None:
    """SIGINT (PX4 shuts down and closes its log), then SIGTERM, then SIGKILL, waiting up to
    ``timeout_s`` after each of the first two (``first=SIGTERM``: begin there)."""
    say = progress or (lambda m: None)
    sequence = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
    for sig in sequence[sequence.index(first):]:
        if proc.poll() is not None:
            return proc.returncode
        try:
            proc.send_signal(sig)
        except ProcessLookupError:
            return proc.returncode
        try:
            return proc.wait(timeout_s if sig != signal.SIGKILL else None)
        except subprocess.TimeoutExpired:
            say(f"{name} did not stop on {signal.Signals(sig).name}")
    return proc.returncode


def exit_status(code: int | None) -> str:
    """A process' return code in words: "exit status 1", "killed by SIGKILL"."""
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def ulog_name(out: Path, n: int = 1) -> str:
    """The name of the run's ``n``-th ULog in its output folder: the run's own name (the
    folder's), ``DIR/<DIR>.ulg``, then ``<DIR>-2.ulg``, ...  PX4 names its logs by its clock,
    which lockstep starts at the same date every run (``log/2026-01-01/00_00_01.ulg``), so
    logs of several runs collected in one place would otherwise share one name."""
    stem = Path(out).resolve().name or "px4"
    return f"{stem}.ulg" if n == 1 else f"{stem}-{n}.ulg"


def collect_ulogs(workdir: Path, out: Path) -> list[tuple[Path, Path]]:
    """Copy PX4's ULog files (``log/**/*.ulg`` of the working folder, oldest first) into
    ``out`` as :func:`ulog_name` gives them; returns (PX4's file, the copy) pairs."""
    found = sorted((workdir / "log").rglob("*.ulg"), key=lambda f: (f.parent.name, f.name))
    pairs = []
    for n, f in enumerate(found, 1):
        dest = out / ulog_name(out, n)
        shutil.copyfile(f, dest)
        pairs.append((f, dest))
    return pairs


def wait_for_file(path: Path, timeout_s: float, proc: subprocess.Popen | None = None) -> bool:
    """Wait until ``path`` exists (False on timeout or when ``proc`` died)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            return True
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False
