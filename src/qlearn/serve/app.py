"""The HTTP shell of `qlearn serve`: a FastAPI app over the `Service`.

FastAPI rather than bare Starlette: the API's request bodies are pydantic models, so the OpenAPI
page at `/docs` is generated from the same types that check the requests, and a non-finite number
(JSON's NaN or Infinity) is refused by the model. FastAPI runs on Starlette, so the bare endpoint
of `benchmarks/serve_load.py` is measured on the very same stack. The two hot endpoints
(decisions and rewards) are answered by plain Starlette routes inside that stack: its middleware
and exception handlers wrap them, FastAPI's per-request handler does not (`_HotRoute`).

Every error is `{"error": "one sentence"}` with its status: 401 no, unknown, revoked or expired
key, 403 wrong role or another experiment's key, 404 unknown experiment, decision or key, 409 a
conflict (a name taken, a different reward for a rewarded decision, a paused experiment), 413 a
body over the limit, 422 a bad field, 429 the key's rate limit, 503 the database unavailable or
an experiment still warming (with Retry-After), and 500 only for a bug, whose sentence carries
the request id its log line has (every answer carries it in `X-Request-Id`).

`/` is the live dashboard, `/docs` Swagger UI (both from files vendored in the package, so they
work offline), `/healthz` whether the database answers, `/readyz` whether every active
experiment is warm too.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Optional

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse, Response
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Route

from qlearn.errors import QlearnError
from qlearn.serve import key_store, operations
from qlearn.serve.experiments import CONTEXT_LIMIT, DECISION_ID, parse_config
from qlearn.serve.keys import RateLimiter, Refused, authorize, bearer, key_hash
from qlearn.serve.metrics import Metrics, Middleware
from qlearn.serve.service import Service

MAX_BATCH = 1000
DEFAULT_RATE_LIMIT = 1000.0  # requests a second per key, BanditDB's default
DEFAULT_MAX_BODY = 1 << 20
DECISIONS_PATH = "/v1/experiments/{name}/decisions"  # the two hot endpoints (`_HotRoute`)
REWARD_PATH = "/v1/decisions/{decision_id}/reward"


class Strict(BaseModel):
    """Strict types: a JSON string or boolean is never coerced into a number (nor a number into a string)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class ExperimentBody(Strict):
    """A new experiment; only name, arms and strategy are required."""

    name: str = Field(examples=["homepage-ads"])
    arms: list[str] = Field(examples=[["ad-a", "ad-b", "ad-c"]])
    strategy: str = Field(examples=["thompson"], description="The simulator's spelling: thompson, ucb1, "
                          "epsilon-greedy:0.1, ..., or the contextual linucb, linear-thompson.")
    features: list[str] = Field(default=[], description="Context feature names (required by contextual strategies).")
    reward_kind: str = Field(default="clicks", description="clicks (0 or 1) or number.")
    reward_range: Optional[list[float]] = Field(default=None, description="[low, high] for reward_kind number.")
    reward_wait_seconds: float = Field(default=3600.0, description="Later rewards are stored, not learned.")
    default_reward: Optional[float] = Field(default=None, description="Learned when no reward came within the "
                                            "wait (default 0 for clicks, none for numbers).")
    burn_in: int = Field(default=0, description="Rewards learned before the strategy chooses (uniform until then).")
    mode: str = Field(default="bandit", description="bandit, apprentice (always the baseline arm) or ab (equal split).")
    baseline: Optional[str] = Field(default=None, description="The apprentice mode's arm (default: the first).")
    min_weight: float = Field(default=0.0, description="Bandit mode: each arm gets at least this share of "
                              "decisions (0 to 1/arms), as GrowthBook's minimum weight.")


class DecisionBody(Strict):
    context: Optional[dict[str, float]] = Field(default=None, description="Feature name to number, each within "
                                                f"+-{CONTEXT_LIMIT:g}.")
    decision_id: Optional[str] = Field(default=None, pattern=DECISION_ID, description="Your id (1 to 200 letters, "
                                       "digits, '.', '_', '~' or '-', starting with a letter or digit: what the "
                                       "reward URL carries as is); the same id again returns the same answer.")


class BatchBody(Strict):
    decisions: list[DecisionBody] = Field(min_length=1, max_length=MAX_BATCH)


class RewardBody(Strict):
    value: float


class KeyBody(Strict):
    role: str = Field(description="admin, writer or reader.")
    experiment: Optional[str] = Field(default=None, description="Bind the key to this experiment only.")
    rate_limit: Optional[float] = Field(default=None, description="Requests a second, above 0 (default: the server's).")
    expires_in_seconds: Optional[float] = Field(default=None, description="The key stops working this many seconds "
                                                "from now (default: never).")


def _sentence(error: dict) -> str:
    """One sentence for a pydantic error: where, and what is wrong."""
    where = ".".join(str(part) for part in error.get("loc", ()) if part != "body") or "the body"
    kind, message = error.get("type", ""), error.get("msg", "is invalid")
    if kind == "json_invalid":
        return "the body is not valid JSON; send an object such as {\"value\": 1}."
    if kind == "missing":
        return f"the field {where!r} is required."
    if kind == "extra_forbidden":
        return f"the field {where!r} is not known here."
    if kind == "finite_number":
        return f"{where} must be a finite number (NaN and Infinity are refused)."
    given = repr(error.get("input"))[:60]
    if kind in ("float_type", "int_type", "int_from_float"):
        number = "whole number" if kind != "float_type" else "number"
        return f"{where} must be a JSON {number}, not a string or true/false; got {given}."
    if kind in ("string_type", "bool_type", "list_type", "dict_type"):
        return f"{where} must be a JSON {kind.split('_')[0].replace('dict', 'object')}; got {given}."
    if kind == "string_pattern_mismatch" and where.endswith("decision_id"):
        return (f"{where} must be 1 to 200 letters, digits, '.', '_', '~' or '-', starting with a letter or "
                f"digit (the reward URL carries it as is); got {given}.")
    return f"{where}: {message[0].lower() + message[1:]}."


def create_app(db: str | None = None, rate_limit: float = DEFAULT_RATE_LIMIT, max_body: int = DEFAULT_MAX_BODY,
               sweep_seconds: float = 1.0) -> FastAPI:
    """The app serving experiments from the database at `db` (an SQLite path or a postgresql:// URL)."""
    service = Service(db, sweep_seconds=sweep_seconds)
    limiter = RateLimiter(rate_limit)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        import asyncio

        service.start(asyncio.get_running_loop())
        try:
            yield
        finally:
            service.stop()  # in-flight requests are answered first: uvicorn drains before this

    app = FastAPI(title="qlearn serve", version="1", lifespan=lifespan, docs_url=None, redoc_url=None,
                  description="Live bandit decisions learned from rewards as they arrive.")
    _offline_docs(app)
    app.state.service = service
    metrics = Metrics(service, max_body)

    async def allowed(request: Request, needed: str, experiment: str | None = None, cost: int = 1):
        """The key's info if it has the role `needed` for `experiment` (None: whatever the key is
        bound to; the key endpoints check the scope themselves), within its rate limit."""
        hashed = key_hash(bearer(request.headers.get("authorization")))
        info = await service.key_info(hashed)
        authorize(info, needed, experiment if experiment is not None else getattr(info, "experiment", None))
        limiter.take(hashed, info.rate_limit, cost)
        return info

    @app.exception_handler(Refused)
    async def refused(request, error: Refused):
        return JSONResponse({"error": str(error)}, error.status, headers=error.headers)

    @app.exception_handler(QlearnError)
    async def bad_input(request, error: QlearnError):  # any other bad input of the library below
        return JSONResponse({"error": str(error)}, 422)

    @app.exception_handler(RequestValidationError)
    async def invalid(request, error: RequestValidationError):
        return JSONResponse({"error": _sentence(error.errors()[0])}, 422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request, error: StarletteHTTPException):
        message = {404: f"there is no endpoint {request.url.path}; see /docs.",
                   405: f"{request.method} is not allowed on {request.url.path}; see /docs."}
        return JSONResponse({"error": message.get(error.status_code, str(error.detail))}, error.status_code)

    dashboard = (STATIC / "dashboard" / "index.html").read_bytes()

    @app.get("/", include_in_schema=False)
    async def dashboard_page():
        """The live dashboard: plain HTML and the vendored uPlot; its script reads the JSON API with
        the reader key the page asks for (kept in the browser tab's session storage only)."""
        return Response(dashboard, media_type="text/html; charset=utf-8")

    @app.get("/healthz", tags=["operations"], summary="Whether the database answers (503 if not)")
    async def healthz():
        return await _health(service)

    @app.get("/readyz", tags=["operations"], summary="Whether the database answers and every active experiment is warm")
    async def readyz():
        answer = await _health(service)
        if answer.status_code != 200:
            return answer
        warming = service.warming()
        if warming:
            return JSONResponse({"status": "warming", "database": "reachable", "warming": warming}, 503,
                                headers={"Retry-After": "1"})
        return JSONResponse({"status": "ready", "database": "reachable"})

    @app.get("/metrics", tags=["operations"], response_class=PlainTextResponse)
    async def prometheus():
        return Response(metrics.text(), media_type="text/plain; version=0.0.4")

    @app.post("/v1/experiments", status_code=201, tags=["experiments"])
    async def create_experiment(body: ExperimentBody, request: Request):
        await allowed(request, "admin", body.name)
        given = body.model_dump(exclude_unset=True)
        config = parse_config({k: v for k, v in given.items() if v is not None or k == "default_reward"})
        created = await service.submit("call", operations.create_experiment, config)
        await service.until_warm(config.name)  # compiled on the warming thread; nothing else waits
        return created

    @app.get("/v1/experiments", tags=["experiments"])
    async def list_experiments(request: Request):
        info = await allowed(request, "reader")
        return {"experiments": await service.submit("call", operations.list_experiments, info.experiment)}

    async def off_thread(function, *args):
        """`function(*args)` on the statistics pool: neither the event loop nor the database thread waits."""
        import asyncio

        return await asyncio.get_running_loop().run_in_executor(service.stats_pool, function, *args)

    @app.get("/v1/experiments/{name}", tags=["experiments"])
    async def show_experiment(name: str, request: Request):
        await allowed(request, "reader", name)
        return await off_thread(operations.describe, await service.submit("call", operations.experiment_numbers, name))

    @app.get("/v1/experiments/{name}/timeline", tags=["experiments"])
    async def show_timeline(name: str, request: Request):
        """Served shares and cumulative means per arm over time (40 buckets since creation), and the log's tail."""
        await allowed(request, "reader", name)
        return await off_thread(operations.timeline, await service.submit("call", operations.timeline_numbers, name))

    for action in ("pause", "resume", "stop"):
        def change(action=action):
            async def endpoint(name: str, request: Request):
                await allowed(request, "admin", name)
                report = None
                if action == "stop":
                    numbers = await service.submit("call", operations.experiment_numbers, name)
                    report = await off_thread(operations.stop_report, numbers)
                return await service.submit("call", operations.change_status, name, action, report)
            endpoint.__name__ = f"{action}_experiment"
            return endpoint
        app.post(f"/v1/experiments/{{name}}/{action}", tags=["experiments"],
                 summary=f"{action.capitalize()} an experiment")(change())

    # The two hot endpoints read their bodies themselves (pydantic-core parses and checks the JSON
    # in one step) and answer with ready bytes, skipping FastAPI's jsonable_encoder. They are
    # answered by plain Starlette routes put first (`_HotRoute`), which skip FastAPI's per-request
    # dependency solving and exit stack too; the FastAPI routes below only document them.
    async def decide(request: Request):
        name = request.path_params["name"]
        await allowed(request, "writer", name)
        body = _parse(DecisionBody, await request.body())
        answers = await service.submit_when_warm("decide", name, [(body.decision_id, body.context)])
        return json_response(answers[0])

    @app.post(DECISIONS_PATH, tags=["decisions"], openapi_extra=_body_doc(DecisionBody))
    async def decide_documented(name: str, request: Request):
        return await decide(request)

    @app.post("/v1/experiments/{name}/decisions/batch", tags=["decisions"])
    async def decide_batch(name: str, body: BatchBody, request: Request):
        await allowed(request, "writer", name, cost=len(body.decisions))
        requests = [(d.decision_id, d.context) for d in body.decisions]
        # Ready bytes: FastAPI's jsonable_encoder took tens of ms for 1,000 answers, on the event loop.
        return json_response({"decisions": await service.submit_when_warm("decide", name, requests)})

    async def reward(request: Request):
        info = await allowed(request, "writer")  # the experiment's own check is the service's
        body = _parse(RewardBody, await request.body())
        return json_response(await service.submit_when_warm("reward", info, request.path_params["decision_id"],
                                                            body.value))

    @app.post(REWARD_PATH, tags=["decisions"], openapi_extra=_body_doc(RewardBody, True))
    async def reward_documented(decision_id: str, request: Request):
        return await reward(request)

    @app.get("/v1/experiments/{name}/log", tags=["experiments"])
    async def export_log(name: str, request: Request, format: str = "csv", rewarded: bool = False):
        await allowed(request, "reader", name)
        if format not in ("csv", "parquet"):
            raise Refused(422, f"format {format!r} is not one of csv, parquet.")
        columns, rows = await service.submit("call", operations.log_rows, name, rewarded)
        if format == "csv":
            return Response(await off_thread(operations.to_csv, columns, rows), media_type="text/csv")
        try:
            return Response(await off_thread(operations.to_parquet, columns, rows),
                            media_type="application/vnd.apache.parquet")
        except ImportError:
            raise Refused(422, "format parquet needs pyarrow on the server; ask for format=csv.") from None

    # Keys: an admin bound to an experiment creates, lists, revokes and rotates only keys bound to
    # that experiment (key_store decides), so no key can make one that opens more than it does.
    @app.post("/v1/keys", status_code=201, tags=["keys"])
    async def create_key(body: KeyBody, request: Request):
        admin = await allowed(request, "admin")
        return await service.submit("call", key_store.create_key, body.role, body.experiment, body.rate_limit,
                                    body.expires_in_seconds, admin)

    @app.get("/v1/keys", tags=["keys"])
    async def list_keys(request: Request, revoked: bool = False):
        admin = await allowed(request, "admin")
        return {"keys": await service.submit("call", key_store.list_keys, admin, revoked)}

    @app.delete("/v1/keys/{key_id}", tags=["keys"])
    async def revoke_key(key_id: str, request: Request):
        admin = await allowed(request, "admin")
        return await service.submit("call", key_store.revoke_key, key_id, admin)

    @app.post("/v1/keys/{key_id}/rotate", status_code=201, tags=["keys"])
    async def rotate_key(key_id: str, request: Request):
        admin = await allowed(request, "admin")
        return await service.submit("call", key_store.rotate_key, key_id, admin)

    # Starlette tries routes in order, and FastAPI put its /docs routes first: the hot ones go first.
    app.router.routes[:0] = [_HotRoute(DECISIONS_PATH, decide), _HotRoute(REWARD_PATH, reward)]
    app.add_middleware(Middleware, metrics=metrics)
    return app


SWITCH_INTERVAL = 0.001  # seconds a thread holds the GIL before another may take it (Python's default: 0.005)
HEALTH_TIMEOUT = 2.0  # seconds the database thread has to answer /healthz
STATIC = Path(__file__).resolve().parent / "static"
OPEN_PATHS = ("/healthz", "/readyz", "/metrics")  # the endpoints that need no key


def _offline_docs(app: FastAPI) -> None:
    """/docs from the vendored Swagger UI (works offline), and an OpenAPI schema that declares the
    bearer key every endpoint but OPEN_PATHS needs (the page's Authorize button sends it)."""
    from fastapi.openapi.docs import get_swagger_ui_html
    from fastapi.openapi.utils import get_openapi
    from starlette.staticfiles import StaticFiles

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/docs", include_in_schema=False)
    async def docs():
        return get_swagger_ui_html(openapi_url="/openapi.json", title="qlearn serve: API",
                                   swagger_js_url="/static/swagger-ui/swagger-ui-bundle.js",
                                   swagger_css_url="/static/swagger-ui/swagger-ui.css",
                                   swagger_favicon_url="/static/swagger-ui/favicon-32x32.png")

    def schema() -> dict:
        if app.openapi_schema is None:
            made = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            made.setdefault("components", {})["securitySchemes"] = {"bearer": {
                "type": "http", "scheme": "bearer",
                "description": "An API key (qlk_...) from qlearn serve keys create or POST /v1/keys."}}
            made["security"] = [{"bearer": []}]
            for path in OPEN_PATHS:
                for operation in made["paths"].get(path, {}).values():
                    operation["security"] = []
            app.openapi_schema = made
        return app.openapi_schema

    app.openapi = schema


async def _health(service: Service) -> JSONResponse:
    """200 when the database thread answers a `SELECT 1` within HEALTH_TIMEOUT, else 503 saying why."""
    import asyncio

    try:
        await asyncio.wait_for(service.submit("call", operations.ping), HEALTH_TIMEOUT)
    except Refused as refusal:
        return JSONResponse({"status": "unavailable", "database": "unreachable", "error": str(refusal)}, 503,
                            headers=refusal.headers)
    except asyncio.TimeoutError:
        return JSONResponse({"status": "unavailable", "database": "not answering",
                             "error": f"the database thread did not answer within {HEALTH_TIMEOUT:g} s (the "
                                      f"database is slow or stuck)."}, 503, headers={"Retry-After": "1"})
    return JSONResponse({"status": "ok", "database": "reachable"})


class _HotRoute(Route):
    """A plain Starlette POST route for a hot endpoint (`async def (request)`), left out of the
    schema: the app's middleware and exception handlers still wrap it, FastAPI's request handler
    (dependency solving, an exit stack per request) does not. Under wrk's load that cut the event
    loop's CPU per request from about 135 to 95 us on the 2-core machine."""

    def __init__(self, path: str, endpoint):
        super().__init__(path, endpoint, methods=["POST"], include_in_schema=False)

    def matches(self, scope):
        match, child_scope = super().matches(scope)
        return match, {**child_scope, "route": self}  # as FastAPI's routes do: the metrics' route label


def json_response(content, status: int = 200) -> Response:
    """`content` as JSON bytes (orjson when installed: several times faster than json)."""
    return Response(_dumps(content), status, media_type="application/json")


def _dumps(content) -> bytes:
    try:
        import orjson
    except ImportError:
        return json.dumps(content, separators=(",", ":"), allow_nan=False).encode()
    return orjson.dumps(content)


def _parse(model: type[Strict], raw: bytes) -> Strict:
    """The body as `model` (an empty body is {}), or a 422 naming the first problem."""
    try:
        return model.model_validate_json(raw or b"{}")
    except ValidationError as error:
        raise Refused(422, _sentence(error.errors()[0])) from None


def _body_doc(model: type[Strict], required: bool = False) -> dict:
    """The OpenAPI requestBody of an endpoint that reads `model` itself."""
    return {"requestBody": {"required": required,
                            "content": {"application/json": {"schema": model.model_json_schema()}}}}


def app_from_env() -> FastAPI:
    """The app `qlearn serve` starts in each uvicorn worker, configured by QLEARN_SERVE_* variables."""
    import sys

    # The warming thread traces programs in Python while requests are answered: hand the GIL
    # over every millisecond (not 5), so an answer waits at most that long for a turn.
    sys.setswitchinterval(SWITCH_INTERVAL)
    return create_app(os.environ.get("QLEARN_SERVE_DB"),
                      rate_limit=float(os.environ.get("QLEARN_SERVE_RATE_LIMIT", DEFAULT_RATE_LIMIT)),
                      max_body=int(os.environ.get("QLEARN_SERVE_MAX_BODY", DEFAULT_MAX_BODY)),
                      sweep_seconds=float(os.environ.get("QLEARN_SERVE_SWEEP_SECONDS", 1.0)))
