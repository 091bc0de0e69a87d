"""MAVLink connection strings as users know them (MAVSDK's), into pymavlink's devices.

``udpin://HOST:PORT`` (listen; ``udp://`` too), ``udpout://HOST:PORT`` (send to),
``tcp://HOST:PORT`` (connect to), ``serial:///dev/DEVICE:BAUD``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from tiltquad_px4.errors import UserError

__all__ = ["Endpoint", "EXAMPLES", "parse_connection"]

#: accepted forms, for error messages and help
EXAMPLES = "udpin://0.0.0.0:14540, udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyAMA0:921600"
_HOST = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?$")


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection: pymavlink's device string and baud rate (serial only)."""

    url: str
    kind: str          #: "udpin", "udpout", "tcp" or "serial"
    device: str        #: pymavlink's ``mavlink_connection`` device
    baud: int = 0


def _host_port(option: str, url: str, rest: str, listen: bool) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep:
        raise UserError(f"{option} {url}: expected HOST:PORT after '//' ({EXAMPLES})")
    if not host and listen:
        host = "0.0.0.0"
    if not _HOST.match(host):
        raise UserError(f"{option} {url}: {host!r} is not a host name or IPv4 address")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise UserError(f"{option} {url}: port {port!r} is not 1..65535")
    return host, int(port)


def parse_connection(url: str, option: str = "--connect") -> Endpoint:
    """The :class:`Endpoint` of ``url``; a bad one raises UserError naming ``option``."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise UserError(f"{option} {url!r}: expected SCHEME://..., one of {EXAMPLES}")
    scheme = scheme.lower()
    if scheme in ("udpin", "udp", "udpout", "tcp"):
        listen = scheme in ("udpin", "udp")
        host, port = _host_port(option, url, rest, listen)
        kind = "udpin" if listen else scheme
        return Endpoint(url, kind, f"{kind}:{host}:{port}")
    if scheme == "serial":
        dev, sep, baud = rest.rpartition(":")
        if not sep or not dev.startswith("/") or len(dev) < 2:
            raise UserError(f"{option} {url}: expected serial:///dev/DEVICE:BAUD")
        if not baud.isdigit() or not 50 <= int(baud) <= 20_000_000:
            raise UserError(f"{option} {url}: baud rate {baud!r} is not a number 50..20000000")
        return Endpoint(url, "serial", dev, int(baud))
    raise UserError(f"{option} {url}: unknown scheme {scheme!r} (expected {EXAMPLES})")
