"""The HTTP API on both databases: idempotence, every error status of every endpoint, keys,
late and default rewards, the modes, statistics, operations and the schema upgrade."""

from __future__ import annotations

import json

import time

import numpy as np
import pytest

from serve_helpers import make_key, running_app


def error_of(answer, status):
    """The one-sentence error of a refused request, after checking its status."""
    assert answer.status_code == status, (answer.status_code, answer.text)
    message = answer.json()["error"]
    assert message.endswith(".") and "\n" not in message and "Traceback" not in message
    return message


def test_idempotent_decisions_and_rewards(api):
    api.experiment()
    first = api.post("/v1/experiments/ads/decisions", "writer", json={"decision_id": "u1"}).json()
    for _ in range(3):  # never a second draw
        assert api.post("/v1/experiments/ads/decisions", "writer", json={"decision_id": "u1"}).json() == first
    batch = api.post("/v1/experiments/ads/decisions/batch", "writer",
                     json={"decisions": [{"decision_id": "u1"}, {"decision_id": "u2"}, {"decision_id": "u2"}]}).json()
    assert batch["decisions"][0] == first and batch["decisions"][1] == batch["decisions"][2]
    assert 0 < first["propensity"] <= 1 and first["arm"] in ("a", "b", "c")
    reward = api.post("/v1/decisions/u1/reward", "writer", json={"value": 1}).json()
    again = api.post("/v1/decisions/u1/reward", "writer", json={"value": 1}).json()
    assert reward["learned"] and not reward["duplicate"] and again["duplicate"]
    shown = api.get("/v1/experiments/ads", "reader").json()
    assert shown["decisions"] == 2 and shown["rewards_learned"] == 1
    assert shown["learned_state"]["rewards"] == 1
    assert sum(shown["learned_state"]["per_arm"]["counts"]) == 1


def test_every_error_status_of_every_endpoint(db_url):
    with running_app(db_url, max_body=20_000, sweep_seconds=0.2) as api:
        api.experiment("ads")
        api.experiment("other")
        bound = make_key(db_url, "writer", "other")
        slow = make_key(db_url, "writer", "ads", rate_limit=2)
        decide = "/v1/experiments/ads/decisions"
        done = api.post(decide, "writer", json={"decision_id": "d-ads"}).json()
        api.post("/v1/decisions/d-ads/reward", "writer", json={"value": 0})
        api.post("/v1/experiments/other/decisions", "writer", json={"decision_id": "d-other"})
        endpoints = [("post", "/v1/experiments", {"name": "x", "arms": ["a", "b"], "strategy": "ucb1"}),
                     ("get", "/v1/experiments", None), ("get", "/v1/experiments/ads", None),
                     ("post", "/v1/experiments/ads/pause", None), ("post", "/v1/experiments/ads/resume", None),
                     ("post", "/v1/experiments/ads/stop", None), ("post", decide, {}),
                     ("post", decide + "/batch", {"decisions": [{}]}), ("post", "/v1/decisions/d-ads/reward", {"value": 0}),
                     ("get", "/v1/experiments/ads/log", None), ("post", "/v1/keys", {"role": "reader"})]
        for method, path, body in endpoints:  # 401: no key, a malformed header, an unknown key
            kwargs = {} if body is None else {"json": body}
            assert "API key" in error_of(getattr(api, method)(path, None, **kwargs), 401)
            error_of(getattr(api, method)(path, None, headers={"Authorization": "Basic abc"}, **kwargs), 401)
            error_of(getattr(api, method)(path, "qlk_not-a-key", **kwargs), 401)
        for method, path, body in endpoints:  # 403: a reader may only read
            kwargs = {} if body is None else {"json": body}
            answer = getattr(api, method)(path, "reader", **kwargs)
            assert answer.status_code == (200 if method == "get" else 403), (path, answer.text)
        assert "writer key" in error_of(api.post(decide, "reader", json={}), 403)
        # a writer bound to "other" cannot touch "ads": decide, reward, read, manage
        api.keys["bound"] = bound
        assert "bound to experiment 'other'" in error_of(api.post(decide, "bound", json={}), 403)
        error_of(api.post("/v1/decisions/d-ads/reward", "bound", json={"value": 1}), 403)
        error_of(api.get("/v1/experiments/ads", "bound"), 403)
        error_of(api.post("/v1/experiments/other/pause", "bound"), 403)
        assert api.post("/v1/experiments/other/decisions", "bound", json={}).status_code == 200
        assert [e["name"] for e in api.get("/v1/experiments", "bound").json()["experiments"]] == ["other"]
        # 404
        for method, path in [("get", "/v1/experiments/nope"), ("post", "/v1/experiments/nope/pause"),
                             ("get", "/v1/experiments/nope/log"), ("get", "/v1/nothing-here")]:
            error_of(getattr(api, method)(path), 404)
        assert "no experiment named 'nope'" in error_of(api.post("/v1/experiments/nope/decisions", "writer", json={}), 404)
        error_of(api.post("/v1/experiments/nope/decisions/batch", "writer", json={"decisions": [{}]}), 404)
        assert "no decision 'zzz'" in error_of(api.post("/v1/decisions/zzz/reward", "writer", json={"value": 1}), 404)
        error_of(api.client.delete("/v1/experiments/ads"), 405)
        error_of(api.get("/v1/decisions/d-ads/reward", "writer"), 405)  # the hot routes take POST only
        # 409
        assert "exists already" in error_of(api.post("/v1/experiments", json={"name": "ads", "arms": ["a", "b"],
                                                                                "strategy": "ucb1"}), 409)
        assert "already rewarded 0" in error_of(api.post("/v1/decisions/d-ads/reward", "writer", json={"value": 1}), 409)
        assert "another experiment" in error_of(api.post(decide, "writer", json={"decision_id": "d-other"}), 409)
        error_of(api.post("/v1/experiments/ads/resume"), 409)  # it is active
        assert api.post("/v1/experiments/ads/pause").json()["status"] == "paused"
        assert "is paused; resume it" in error_of(api.post(decide, "writer", json={}), 409)
        assert api.post("/v1/decisions/d-ads/reward", "writer", json={"value": 0}).status_code == 200
        assert api.post("/v1/experiments/ads/resume").json()["status"] == "active"
        # 413
        assert "limit" in error_of(api.post(decide, "writer", content=b"{" + b" " * 30_000 + b"}",
                                            headers={"content-type": "application/json"}), 413)
        # 422: one sentence naming the problem
        create = "/v1/experiments"
        cases = [(create, {"arms": ["a", "b"], "strategy": "ucb1"}, "'name' is required"),
                 (create, {"name": "y", "arms": ["a"], "strategy": "ucb1"}, "at least 2 arms"),
                 (create, {"name": "y", "arms": ["a", "a"], "strategy": "ucb1"}, "more than once"),
                 (create, {"name": "y", "arms": ["a", "b"], "strategy": "thomson"}, "did you mean thompson"),
                 (create, {"name": "y", "arms": ["a", "b"], "strategy": "linucb"}, "needs features"),
                 (create, {"name": "y", "arms": ["a", "b"], "strategy": "ucb1", "baseline": "z"}, "baseline 'z'"),
                 (create, {"name": "y", "arms": ["a", "b"], "strategy": "ucb1", "mode": "sometimes"}, "mode"),
                 (create, {"name": "y", "arms": ["a", "b"], "strategy": "thompson", "reward_kind": "number",
                           "reward_range": [0, 10]}, "click rates in [0, 1]"),
                 (create, {"name": "y", "arms": ["a", "b"], "strategy": "ucb1", "min_weight": 0.6}, "[0, 1/2]"),
                 (create, {"name": "y", "arms": ["a", "b"], "strategy": "ucb1", "min_weight": 0.1, "mode": "ab"},
                  "bandit only"),
                 (create, {"name": "y", "arms": ["a", "b"], "strategy": "ucb1", "colour": 1}, "'colour' is not known")]
        for path, body, phrase in cases:
            assert phrase in error_of(api.post(path, json=body), 422)
        fresh = api.post(decide, "writer", json={}).json()["decision_id"]
        assert "clicks, 0 or 1" in error_of(api.post(f"/v1/decisions/{fresh}/reward", "writer", json={"value": 2}), 422)
        for bad in (b'{"value": NaN}', b'{"value": Infinity}', b'{"value": -Infinity}'):
            assert "finite" in error_of(api.post(f"/v1/decisions/{fresh}/reward", "writer", content=bad,
                                                 headers={"content-type": "application/json"}), 422)
        assert "not valid JSON" in error_of(api.post(decide, "writer", content=b"{oops",
                                                     headers={"content-type": "application/json"}), 422)
        error_of(api.post(decide + "/batch", "writer", json={"decisions": [{}] * 1001}), 422)
        error_of(api.post(decide + "/batch", "writer", json={"decisions": []}), 422)
        error_of(api.get("/v1/experiments/ads/log?format=xml", "reader"), 422)
        error_of(api.post("/v1/keys", json={"role": "boss"}), 422)
        api.experiment("ctx", strategy="linucb", features=["age", "mobile"])
        ctx = "/v1/experiments/ctx/decisions"
        assert "lacks feature 'mobile'" in error_of(api.post(ctx, "writer", json={"context": {"age": 1}}), 422)
        assert "'height'" in error_of(api.post(ctx, "writer", json={"context": {"age": 1, "mobile": 0,
                                                                                 "height": 2}}), 422)
        assert "decision 1: " in error_of(api.post(ctx + "/batch", "writer", json={"decisions": [
            {"context": {"age": 1, "mobile": 0}}, {"context": {"age": 1}}]}), 422)
        assert "finite" in error_of(api.post(ctx, "writer", content=b'{"context": {"age": NaN, "mobile": 0}}',
                                             headers={"content-type": "application/json"}), 422)
        # 429: a key's own rate limit (2 a second) and the wait in Retry-After
        api.keys["slow"] = slow
        answers = [api.post(decide, "slow", json={}) for _ in range(4)]
        assert [a.status_code for a in answers[:2]] == [200, 200]
        assert "rate limit of 2" in error_of(answers[3], 429) and answers[3].headers["retry-after"]
        # stop: the best arm with its probability, then no more decisions
        stopped = api.post("/v1/experiments/ads/stop").json()
        assert stopped["report"]["best_arm"] in ("a", "b", "c") and 0 < stopped["report"]["probability_best"] <= 1
        refusal = error_of(api.post(decide, "writer", json={}), 409)
        assert "is stopped for good" in refusal and "create a new experiment" in refusal and "resume it" not in refusal
        assert "cannot resume" in error_of(api.post("/v1/experiments/ads/resume"), 409)  # as the refusal says
        assert done["decision_id"] == "d-ads"


def test_late_reward_is_stored_not_learned_and_silence_gets_the_default(db_url):
    with running_app(db_url, sweep_seconds=0.1) as api:
        api.experiment("quick", reward_wait_seconds=0.3, default_reward=0)
        ids = [api.post("/v1/experiments/quick/decisions", "writer", json={}).json()["decision_id"] for _ in range(3)]
        assert api.post(f"/v1/decisions/{ids[0]}/reward", "writer", json={"value": 1}).json()["learned"]
        time.sleep(1.0)  # past the wait: ids[1] and ids[2] get the default reward 0
        late = api.post(f"/v1/decisions/{ids[1]}/reward", "writer", json={"value": 1}).json()
        assert late["learned"] is False and "stored, not learned" in late["note"]
        shown = api.get("/v1/experiments/quick").json()
        assert shown["rewards_learned"] == 3 and shown["rewards_not_learned"] == 1
        assert shown["learned_state"]["rewards"] == 3
        assert sum(shown["learned_state"]["per_arm"]["sums"]) == 1  # one click, two defaults of 0
        log = api.get("/v1/experiments/quick/log", "reader").text.splitlines()
        rewards = {line.split(",")[0]: line.split(",")[4] for line in log[1:]}
        assert rewards == {ids[0]: "1.0", ids[1]: "1.0", ids[2]: "0.0"}  # the client's late value is what happened


def test_modes_apprentice_ab_and_burn_in(api):
    api.experiment("appr", mode="apprentice", baseline="b")
    api.experiment("split", mode="ab")
    api.experiment("burn", strategy="greedy", burn_in=5)
    for _ in range(6):
        answer = api.post("/v1/experiments/appr/decisions", "writer", json={}).json()
        assert (answer["arm"], answer["propensity"], answer["served_by"]) == ("b", 1.0, "baseline")
        api.post(f"/v1/decisions/{answer['decision_id']}/reward", "writer", json={"value": 1})
    assert api.get("/v1/experiments/appr").json()["learned_state"]["rewards"] == 6  # learning anyway
    split = api.post("/v1/experiments/split/decisions/batch", "writer", json={"decisions": [{}] * 300}).json()
    assert [d["propensity"] for d in split["decisions"]] == pytest.approx([1 / 3] * 300)
    counts = np.bincount([d["arm_index"] for d in split["decisions"]], minlength=3)
    assert counts.min() > 60  # an even split, not one arm
    shown = api.get("/v1/experiments/split").json()
    assert [a["intended_share"] for a in shown["arms"]] == pytest.approx([1 / 3] * 3)
    assert shown["sample_ratio"]["mismatch"] is False
    served = []
    for _ in range(8):
        answer = api.post("/v1/experiments/burn/decisions", "writer", json={}).json()
        served.append(answer["served_by"])
        api.post(f"/v1/decisions/{answer['decision_id']}/reward", "writer", json={"value": 1})
    assert served == ["uniform"] * 5 + ["strategy"] * 3


def test_min_weight_serves_every_arm_at_least_its_share(api):
    """Greedy after one click on one arm would serve only that arm; a minimum weight of 0.2 on 3 arms
    serves it (1 - 3 * 0.2) * 1 + 0.2 = 0.6 and each other arm 0.2, in propensity and in traffic."""
    api.experiment("floor", strategy="greedy", min_weight=0.2)
    first = api.post("/v1/experiments/floor/decisions", "writer", json={}).json()
    api.post(f"/v1/decisions/{first['decision_id']}/reward", "writer", json={"value": 1})
    best = first["arm_index"]
    served = api.post("/v1/experiments/floor/decisions/batch", "writer", json={"decisions": [{}] * 1000}).json()
    arms = np.array([d["arm_index"] for d in served["decisions"]])
    propensities = np.array([d["propensity"] for d in served["decisions"]])
    assert propensities == pytest.approx(np.where(arms == best, 0.6, 0.2))
    counts = np.bincount(arms, minlength=3)
    others = np.delete(counts, best)
    assert (abs(others - 200) < 65).all() and abs(counts[best] - 600) < 80, counts  # 5 standard deviations
    shown = api.get("/v1/experiments/floor").json()
    assert shown["arms"][best]["intended_share"] == pytest.approx((1 / 3 + 600) / 1001, abs=1e-6)


def test_operations_healthz_metrics_docs(api):
    api.experiment()
    answer = api.post("/v1/experiments/ads/decisions", "writer", json={}).json()
    api.post(f"/v1/decisions/{answer['decision_id']}/reward", "writer", json={"value": 1})
    assert api.client.get("/healthz").json() == {"status": "ok", "database": "reachable"}
    assert api.client.get("/readyz").json() == {"status": "ready", "database": "reachable"}
    text = api.client.get("/metrics").text
    assert f'qlearn_serve_decisions_total{{arm="{answer["arm"]}",experiment="ads"}} 1.0' in text
    assert f'qlearn_serve_rewards_total{{arm="{answer["arm"]}",experiment="ads"}} 1.0' in text
    assert 'qlearn_serve_request_seconds_bucket{le="0.001",route="/v1/experiments/{name}/decisions"}' in text
    assert 'qlearn_serve_requests_total{method="POST",route="/v1/experiments/{name}/decisions",status="200"} 1.0' in text
    page = api.client.get("/docs").text  # Swagger UI from the package, not a CDN: it works offline
    assets = ["/static/swagger-ui/swagger-ui-bundle.js", "/static/swagger-ui/swagger-ui.css"]
    assert all(asset in page for asset in assets) and "cdn" not in page.lower()
    assert all(api.client.get(asset).status_code == 200 for asset in assets)
    assert "SwaggerUIBundle" in api.client.get(assets[0]).text
    schema = api.client.get("/openapi.json").json()
    paths = schema["paths"]
    assert "/v1/decisions/{decision_id}/reward" in paths and "/v1/experiments/{name}/decisions/batch" in paths
    # The hot endpoints are answered by plain routes, and still documented, bodies included.
    decide = paths["/v1/experiments/{name}/decisions"]["post"]
    reward = paths["/v1/decisions/{decision_id}/reward"]["post"]
    assert "decision_id" in json.dumps(decide["requestBody"]) and "value" in json.dumps(reward["requestBody"])
    assert schema["components"]["securitySchemes"]["bearer"] == {**schema["components"]["securitySchemes"]["bearer"],
                                                                 "type": "http", "scheme": "bearer"}
    assert schema["security"] == [{"bearer": []}] and paths["/healthz"]["get"]["security"] == []
    assert "/v1/keys/{key_id}" in paths and "delete" in paths["/v1/keys/{key_id}"]


def test_keys_are_stored_as_hashes_and_admins_make_keys(api, db_url):
    api.experiment()
    made = api.post("/v1/keys", json={"role": "reader", "experiment": "ads"}).json()
    api.keys["made"] = made["key"]
    assert api.get("/v1/experiments/ads", "made").status_code == 200
    from qlearn.serve.database import Database
    from qlearn.serve.keys import key_hash

    db = Database(db_url)
    stored = [row[0] for row in db.query("SELECT hash FROM api_keys")]
    db.close()
    assert key_hash(made["key"]) in stored and made["key"] not in stored


def test_schema_upgrades_in_place(db_url):
    from qlearn.serve import schema
    from qlearn.serve.database import Database

    db = Database(db_url)
    assert schema.migrate(db, target=1) == 0
    with db.transaction():
        db.execute("INSERT INTO api_keys (hash, role, experiment, created) VALUES ('h', 'admin', NULL, 1.0)")
    assert schema.migrate(db) == 1  # version 1 -> 3 keeps the rows, adds the rate limit, the id and expiry
    with db.transaction():
        assert db.query("SELECT hash, role, rate_limit, id, expires, revoked FROM api_keys") == \
            [("h", "admin", None, "h", None, None)]
        assert schema.current_version(db) == schema.VERSION == 3
        db.execute("UPDATE schema_version SET version = 99")
    from qlearn.errors import QlearnError

    with pytest.raises(QlearnError, match="newer than this qlearn"):
        schema.migrate(db)
    db.close()
