"""The live view: a Foxglove WebSocket server on 127.0.0.1 fed by a recorder's channels."""

from __future__ import annotations

from typing import Any

from tiltquad_px4.errors import UserError

__all__ = ["DEFAULT_LIVE_PORT", "start_live_server"]

#: the port Foxglove connects to by default (``ws://127.0.0.1:8765``)
DEFAULT_LIVE_PORT = 8765


def start_live_server(context: Any, port: int) -> Any:
    """Start the SDK's WebSocket server on 127.0.0.1:``port`` for the channels of ``context``.

    Raises
    ------
    UserError
        The port is out of range or cannot be listened on (``--live-port`` names it).
    """
    import foxglove

    if not 0 <= int(port) <= 65535:
        raise UserError(f"--live-port {port}: not a TCP port (0-65535)")
    try:
        return foxglove.start_server(name="tiltquad-px4", host="127.0.0.1", port=int(port),
                                     context=context)
    except Exception as exc:  # the SDK raises its own error type for a busy port
        raise UserError(f"--live-port {port}: cannot listen on 127.0.0.1: {exc}") from None
