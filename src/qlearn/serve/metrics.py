"""Operations: `/metrics` in Prometheus' text format and one debug log line per request.

Request counts and latencies are prometheus_client metrics in the app's own registry (so two apps
in one process, as in the tests, never share them); decisions and rewards per arm are read at
scrape time from the counts the service keeps. Metrics are per process: with `--workers N`
each scrape reaches one worker.
"""

from __future__ import annotations

import logging
import time


log = logging.getLogger("qlearn.serve.requests")
LATENCY_BUCKETS = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)


class _ArmCounts:
    """A prometheus_client collector of the service's per-arm decision and reward counts."""

    def __init__(self, service):
        self.service = service

    def collect(self):
        from prometheus_client.core import CounterMetricFamily

        for kind in ("decisions", "rewards"):
            family = CounterMetricFamily(f"qlearn_serve_{kind}", f"{kind.capitalize()} answered by this process, per arm.",
                                         labels=["experiment", "arm"])
            for (experiment, arm), count in sorted(self.service.counts[kind].items()):
                family.add_metric([experiment, arm], count)
            yield family


class Metrics:
    """The registry, and an ASGI middleware that counts, times and logs every request and refuses
    bodies over `max_body` bytes (413) before the app reads them."""

    def __init__(self, service, max_body: int):
        from prometheus_client import CollectorRegistry, Counter, Histogram

        self.registry = CollectorRegistry()
        self.requests = Counter("qlearn_serve_requests", "HTTP requests answered.", ["method", "route", "status"],
                                registry=self.registry)
        self.latency = Histogram("qlearn_serve_request_seconds", "Time to answer a request.", ["route"],
                                 buckets=LATENCY_BUCKETS, registry=self.registry)
        self.registry.register(_ArmCounts(service))
        self.max_body = max_body

    def text(self) -> bytes:
        from prometheus_client import generate_latest

        return generate_latest(self.registry)

    def middleware(self, app):
        metrics = self

        async def asgi(scope, receive, send):
            if scope["type"] != "http":
                return await app(scope, receive, send)
            started = time.perf_counter()
            status = [500]

            async def sending(message):
                if message["type"] == "http.response.start":
                    status[0] = message["status"]
                await send(message)

            receive = await metrics._bounded(scope, receive, sending)
            if receive is not None:
                await app(scope, receive, sending)
            route = getattr(scope.get("route"), "path", "unmatched")
            elapsed = time.perf_counter() - started
            metrics.requests.labels(scope["method"], route, str(status[0])).inc()
            metrics.latency.labels(route).observe(elapsed)
            if log.isEnabledFor(logging.DEBUG):
                log.debug("%s %s %d %.2f ms", scope["method"], scope["path"], status[0], elapsed * 1e3)

        return asgi

    async def _bounded(self, scope, receive, send):
        """`receive` if the body fits (a chunked body is read here and replayed), else None after a 413."""
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None:
            if not length.isdigit() or int(length) > self.max_body:
                await _refuse(send, 413, f"the body is {length.decode()} bytes; the limit is {self.max_body:,}.")
                return None
            return receive
        if headers.get(b"transfer-encoding", b"").lower() != b"chunked":
            return receive
        chunks, size = [], 0
        while True:
            message = await receive()
            chunks.append(message)
            size += len(message.get("body", b""))
            if size > self.max_body:
                await _refuse(send, 413, f"the body is over the limit of {self.max_body:,} bytes.")
                return None
            if not message.get("more_body", False):
                break

        async def replay():
            return chunks.pop(0) if chunks else {"type": "http.disconnect"}

        return replay


async def _refuse(send, status: int, message: str) -> None:
    import json

    body = json.dumps({"error": message}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


