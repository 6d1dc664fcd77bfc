"""uvicorn's HTTP protocol with a deadline for each request's head, against idle and slowloris
connections.

uvicorn closes a connection idle for `timeout_keep_alive` seconds after an answer, but not one
that never finishes a request: a client that connects and sends nothing, or sends its headers a
byte at a time, holds its socket and file descriptor for good. Here a connection must complete
each request's head (request line and headers) within `head_timeout()` seconds (10 unless
`qlearn serve --head-timeout` says otherwise) of connecting, or of
the first byte of the next request after an answer, else it is closed. `qlearn serve` passes
this class to uvicorn as `http="qlearn.serve.connections:TimedProtocol"`.
"""

from __future__ import annotations

import os

from uvicorn.protocols.http.auto import AutoHTTPProtocol

HEAD_TIMEOUT_VARIABLE = "QLEARN_SERVE_HEAD_TIMEOUT"  # set by `qlearn serve --head-timeout`
DEFAULT_HEAD_TIMEOUT = 10.0  # seconds for a request line and its headers
KEEP_ALIVE_TIMEOUT = 5  # seconds an idle keep-alive connection stays open after an answer


def head_timeout() -> float:
    """Seconds a request's head may take (read per connection: the CLI sets it before uvicorn starts)."""
    return float(os.environ.get(HEAD_TIMEOUT_VARIABLE, DEFAULT_HEAD_TIMEOUT))


class TimedProtocol(AutoHTTPProtocol):
    """uvicorn's own protocol (httptools if installed, else h11) plus the head deadline."""

    _head_timer = None

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        self._arm_head_timer()

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        if self._head_timer is None and self._awaiting_head():
            self._arm_head_timer()  # bytes of a new request arrived: its head has head_timeout() seconds

    def connection_lost(self, exc) -> None:
        self._cancel_head_timer()
        super().connection_lost(exc)

    def _awaiting_head(self) -> bool:
        """No request is being answered: the connection is between requests or inside a head."""
        return self.cycle is None or self.cycle.response_complete

    def _arm_head_timer(self) -> None:
        self._head_timer = self.loop.call_later(head_timeout(), self._head_deadline, self.cycle)

    def _cancel_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_deadline(self, cycle_when_armed) -> None:
        self._head_timer = None
        # Still no new request head since the timer started: close. Otherwise a head completed in time.
        if self.cycle is cycle_when_armed and self._awaiting_head() and not self.transport.is_closing():
            self.transport.close()
        elif not self._awaiting_head():
            return
        elif not self.transport.is_closing():
            self._arm_head_timer()  # a head completed and was answered since: time the next one
