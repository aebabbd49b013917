"""`follow-fleet run --foxglove`: the recording's channels (fleet/recording.py) live on a WebSocket.

The foxglove-sdk's server speaks the Foxglove WebSocket protocol; open Foxglove and connect to
ws://127.0.0.1:8765. It binds to localhost by default: the coordinator's view carries every robot's
position, so reaching it from another machine is an explicit choice (`--foxglove-host`), or an SSH tunnel.
"""

from __future__ import annotations

import logging

import foxglove
from foxglove.websocket import WebSocketServer

from fleet.recording import FleetLog

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765


def serve(fleet_log: FleetLog, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
          name: str = "socialfollow coordinator") -> WebSocketServer:
    """Serve everything `fleet_log` logs from now on at ws://host:port (port 0: any free port; read
    `.port` of the result). Stop it with `.stop()`."""
    server = foxglove.start_server(name=name, host=host, port=port, context=fleet_log.context)
    log.info("foxglove live view url=ws://%s:%d", host, server.port)
    return server
