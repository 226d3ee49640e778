"""View ``osc``: forwards the fused scene to HOST:PORT in the Server→View format of SPEC.md §2 —
the default way to reach Max/Pd, TouchDesigner and SuperCollider."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from kuatro import hookimpl
from kuatro.client import UdpSender
from kuatro.scene import SceneFrame
from kuatro.server import SceneEncoder, parse_address
from kuatro.view import View


@dataclass(frozen=True)
class OscOptions:
    host: str = "127.0.0.1"
    port: int = 7001
    #: resend hand states at least this often, so that a patch opened late learns them
    hand_refresh_s: float = 1.0


class OscView(View):
    """``--osc-view HOST:PORT`` or, in an installation file, ``views: {osc: {host, port}}``."""

    name = "osc"
    description = "sends the fused skeletons to HOST:PORT as OSC (Max/Pd, TouchDesigner, SuperCollider)"
    Options = OscOptions

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        if not argument:
            return {}
        if "=" in argument:
            return super()._parse_argument(argument)
        host, port = parse_address(argument, what="osc view")
        return {"host": host, "port": port}

    def open(self) -> None:
        self._sender = UdpSender((self.options.host, self.options.port))
        self._encoder = SceneEncoder(self.options.hand_refresh_s)

    def _update(self, frame: SceneFrame) -> None:
        for data in self._encoder.encode(frame):
            self._sender.send(data)

    def close(self) -> None:
        sender = getattr(self, "_sender", None)
        if sender is not None:
            sender.close()


@hookimpl
def register_views(register: Any) -> None:
    register(OscView)
