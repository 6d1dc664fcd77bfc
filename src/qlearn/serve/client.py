"""`Client(url, key)`: decide and reward from Python, over httpx."""

from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence

from qlearn.errors import QlearnError


class ServeError(QlearnError):
    """The service refused a request: its HTTP status and its one-sentence reason."""

    def __init__(self, status: int, message: str):
        super().__init__(f"{message} (HTTP {status})")
        self.status = status


class Client:
    """A connection to a running `qlearn serve`; every method returns the JSON answer as a dict.

    Args:
        url: e.g. "http://127.0.0.1:8000". key: an API key (writer to decide and reward).
        timeout: seconds per request.
    """

    def __init__(self, url: str, key: str, timeout: float = 10.0):
        try:
            import httpx
        except ImportError:
            raise QlearnError("qlearn.serve.Client needs httpx; install it with pip install 'qlearn[serve]'.") from None
        self.http = httpx.Client(base_url=url.rstrip("/"), timeout=timeout,
                                 headers={"Authorization": f"Bearer {key}"})

    def _call(self, method: str, path: str, **kwargs) -> Any:
        import httpx

        try:
            answer = self.http.request(method, path, **kwargs)
        except httpx.HTTPError as error:
            raise QlearnError(f"cannot reach the service at {self.http.base_url}: {error}.") from None
        if answer.status_code >= 400:
            try:
                message = answer.json().get("error", answer.text)
            except ValueError:
                message = answer.text
            raise ServeError(answer.status_code, message)
        return answer.json() if answer.headers.get("content-type", "").startswith("application/json") else answer.text

    def decide(self, experiment: str, context: Optional[Mapping[str, float]] = None,
               decision_id: Optional[str] = None) -> dict:
        """{decision_id, arm, arm_index, propensity, ...}: the arm to show now."""
        body = {k: v for k, v in (("context", context), ("decision_id", decision_id)) if v is not None}
        return self._call("POST", f"/v1/experiments/{experiment}/decisions", json=body)

    def decide_many(self, experiment: str, requests: Sequence[Mapping]) -> list[dict]:
        """Up to 1,000 decisions at once; each request a dict with optional context and decision_id."""
        return self._call("POST", f"/v1/experiments/{experiment}/decisions/batch",
                          json={"decisions": list(requests)})["decisions"]

    def reward(self, decision_id: str, value: float) -> dict:
        """Report a decision's reward; {learned, duplicate, note, ...}."""
        return self._call("POST", f"/v1/decisions/{decision_id}/reward", json={"value": value})

    def create_experiment(self, name: str, arms: Sequence[str], strategy: str, **settings) -> dict:
        """Create an experiment (admin). The server compiles its strategy first: allow minutes."""
        return self._call("POST", "/v1/experiments", timeout=300.0,
                          json={"name": name, "arms": list(arms), "strategy": strategy, **settings})

    def experiment(self, name: str) -> dict:
        """Settings, status and per-arm statistics."""
        return self._call("GET", f"/v1/experiments/{name}")

    def log(self, name: str, rewarded: bool = False) -> str:
        """The decision log as CSV text."""
        return self._call("GET", f"/v1/experiments/{name}/log", params={"rewarded": str(rewarded).lower()})

    def stop(self, name: str) -> dict:
        return self._call("POST", f"/v1/experiments/{name}/stop")

    def close(self) -> None:
        self.http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
