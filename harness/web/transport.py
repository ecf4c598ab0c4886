"""The WebSocket protocol of both servers: uvicorn's sans-I/O websockets protocol, except that
once the server has sent its close frame nothing more is read from that connection.

uvicorn keeps reading (and parsing, then discarding) until the peer's close reply arrives;
a page that floods the server goes on sending after it is closed, and parsing those
thousands of frames on the event loop would delay every other page's frames (issue 32,
item 5). The connection is closed as soon as data arrives after the close frame: the close
frame itself is already written, so the page still learns the code (1008, 1009, ...).
"""

from __future__ import annotations

from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol


class ClosingWebSocketProtocol(WebSocketsSansIOProtocol):
    """:class:`WebSocketsSansIOProtocol` that stops reading once it has sent its close."""

    def data_received(self, data: bytes) -> None:
        if self.close_sent and self.handshake_complete and not self.transport.is_closing():
            self.transport.close()  # our close frame is flushed first; the rest is not read
            return
        if self.transport.is_closing():
            return
        super().data_received(data)


__all__ = ["ClosingWebSocketProtocol"]
