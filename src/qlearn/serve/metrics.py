"""Operations: `/metrics` in Prometheus' text format, one debug log line per request, and a
request id on every answer (`X-Request-Id`) that an unexpected error's JSON sentence and its log
line both carry.

Request counts and latencies are kept per app (so two apps in one process, as in the tests, never
share them) and shown through prometheus_client's text format; decisions and rewards per arm are read at
scrape time from the counts the service keeps. Metrics are per process: with `--workers N`
each scrape reaches one worker.
"""

from __future__ import annotations

import bisect
import itertools
import logging
import secrets
import time


log = logging.getLogger("qlearn.serve.requests")
# Request ids: a random prefix per process and a counter, 16 hex digits. They only need to be
# unique in the logs; `secrets.token_hex` per request, a getrandom system call each, was 7% of
# the event loop's samples under wrk's load (py-spy).
_ID_PREFIX = secrets.token_hex(4)
_ID_COUNTER = itertools.count()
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


class _Requests:
    """A prometheus_client collector of request counts and latencies, kept as plain numbers.

    prometheus_client's own Counter and Histogram take a lock and look their labels up on every
    observation; with one event loop per process the middleware needs neither, so it adds to a
    dict and a bucket list, and the families are built only when `/metrics` is scraped.
    """

    def __init__(self):
        self.counts: dict[tuple[str, str, int], int] = {}  # (method, route, status) -> requests
        self.latency: dict[str, list] = {}  # route -> [per-bucket counts (last: +Inf), sum of seconds]

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        key = (method, route, status)
        self.counts[key] = self.counts.get(key, 0) + 1
        entry = self.latency.get(route)
        if entry is None:
            entry = self.latency[route] = [[0] * (len(LATENCY_BUCKETS) + 1), 0.0]
        entry[0][bisect.bisect_left(LATENCY_BUCKETS, seconds)] += 1
        entry[1] += seconds

    def collect(self):
        from prometheus_client.core import CounterMetricFamily, HistogramMetricFamily

        requests = CounterMetricFamily("qlearn_serve_requests", "HTTP requests answered.",
                                       labels=["method", "route", "status"])
        for (method, route, status), count in sorted(self.counts.items()):
            requests.add_metric([method, route, str(status)], count)
        yield requests
        latency = HistogramMetricFamily("qlearn_serve_request_seconds", "Time to answer a request.", labels=["route"])
        for route, (buckets, total) in sorted(self.latency.items()):
            cumulative = list(itertools.accumulate(buckets))
            edges = [repr(float(edge)) for edge in LATENCY_BUCKETS] + ["+Inf"]
            latency.add_metric([route], list(zip(edges, cumulative)), total)
        yield latency


class Metrics:
    """The registry of one app, and the body limit its `Middleware` enforces (413 over `max_body` bytes)."""

    def __init__(self, service, max_body: int):
        from prometheus_client import CollectorRegistry

        self.registry = CollectorRegistry()
        self.requests = _Requests()
        self.registry.register(self.requests)
        self.registry.register(_ArmCounts(service))
        self.max_body = max_body

    def text(self) -> bytes:
        from prometheus_client import generate_latest

        return generate_latest(self.registry)


class Middleware:
    """Counts, times and (at debug level) logs each request; refuses oversized bodies first; gives
    each request an id (the `X-Request-Id` header of its answer) and turns an unexpected error into
    a JSON 500 naming that id, logged once with it and its traceback.
    Added with `app.add_middleware(Middleware, metrics=...)`."""

    def __init__(self, app, metrics: Metrics):
        self.app, self.metrics = app, metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        started = time.perf_counter()
        status = [500, False]  # the status sent, and whether the answer has started
        request_id = f"{_ID_PREFIX}{next(_ID_COUNTER) & 0xFFFFFFFF:08x}"
        header = (b"x-request-id", request_id.encode())

        async def sending(message):
            if message["type"] == "http.response.start":
                status[0], status[1] = message["status"], True
                message = {**message, "headers": [*message.get("headers", ()), header]}
            await send(message)

        try:
            receive = await self._bounded(scope, receive, sending)
            if receive is not None:
                await self.app(scope, receive, sending)
        except Exception:
            log.exception("request %s: %s %s failed", request_id, scope["method"], scope["path"])
            if not status[1]:
                await _refuse(sending, 500, f"the server failed on this request (request id {request_id}); the "
                                            f"server's log line with this id says why.", request_id)
        route = getattr(scope.get("route"), "path", "unmatched")
        elapsed = time.perf_counter() - started
        self.metrics.requests.observe(scope["method"], route, status[0], elapsed)
        if log.isEnabledFor(logging.DEBUG):
            log.debug("%s %s %d %.2f ms (request %s)", scope["method"], scope["path"], status[0], elapsed * 1e3,
                      request_id)

    async def _bounded(self, scope, receive, send):
        """`receive` if the body fits (a chunked body is read here and replayed), else None after a 413."""
        length, chunked = None, False
        for name, value in scope.get("headers") or ():
            if name == b"content-length":
                length = value
            elif name == b"transfer-encoding":
                chunked = value.lower() == b"chunked"
        if length is not None:
            if not length.isdigit() or int(length) > self.metrics.max_body:
                await _refuse(send, 413, f"the body is {length.decode()} bytes; the limit is {self.metrics.max_body:,}.")
                return None
            return receive
        if not chunked:
            return receive
        chunks, size = [], 0
        while True:
            message = await receive()
            chunks.append(message)
            size += len(message.get("body", b""))
            if size > self.metrics.max_body:
                await _refuse(send, 413, f"the body is over the limit of {self.metrics.max_body:,} bytes.")
                return None
            if not message.get("more_body", False):
                break

        async def replay():
            return chunks.pop(0) if chunks else {"type": "http.disconnect"}

        return replay


async def _refuse(send, status: int, message: str, request_id: str | None = None) -> None:
    import json

    body = json.dumps({"error": message, **({"request_id": request_id} if request_id else {})}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


