"""Keys: public ids, listing, revocation, rotation and expiry on both databases, every escalation
path a bound admin might try, strict validation, and the CLI's key commands (fast, no JAX, one
sentence for a broken database)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from serve_helpers import SRC, make_key, running_app
from test_api import error_of


def test_bound_admins_cannot_escalate_and_keys_are_listed_revoked_rotated(db_url):
    with running_app(db_url, sweep_seconds=0.2) as api:
        api.experiment("home")
        api.experiment("other")
        api.keys["home-admin"] = make_key(db_url, "admin", "home")
        # escalation: an unbound key, another experiment's key, a key for an experiment that does not exist
        assert "only keys bound to it" in error_of(api.post("/v1/keys", "home-admin", json={"role": "admin"}), 403)
        error_of(api.post("/v1/keys", "home-admin", json={"role": "reader", "experiment": "other"}), 403)
        error_of(api.post("/v1/keys", "home-admin", json={"role": "reader", "experiment": "nope"}), 403)
        assert "no experiment named 'nope'" in error_of(api.post("/v1/keys", json={"role": "reader",
                                                                                   "experiment": "nope"}), 404)
        error_of(api.post("/v1/experiments", "home-admin", json={"name": "third", "arms": ["a", "b"],
                                                                  "strategy": "ucb1"}), 403)
        for role in ("writer", "reader"):
            error_of(api.post("/v1/keys", role, json={"role": "reader"}), 403)
            error_of(api.get("/v1/keys", role), 403)
        # strict, finite, positive rate limits and expiries
        for bad in (-1, 0, 1e7, "5", True):
            assert "rate_limit" in error_of(api.post("/v1/keys", json={"role": "reader", "rate_limit": bad}), 422)
        for raw in (b'{"role": "reader", "rate_limit": NaN}', b'{"role": "reader", "rate_limit": Infinity}'):
            error_of(api.post("/v1/keys", content=raw, headers={"content-type": "application/json"}), 422)
        for bad in (-1, 0, 1e12, "60"):
            error_of(api.post("/v1/keys", json={"role": "reader", "expires_in_seconds": bad}), 422)
        # a bound admin makes, lists, rotates and revokes the keys of its own experiment only
        made = api.post("/v1/keys", "home-admin", json={"role": "writer", "experiment": "home", "rate_limit": 50})
        assert made.status_code == 201, made.text
        made = made.json()
        assert made["key"].startswith("qlk_") and len(made["id"]) == 16 and made["rate_limit"] == 50
        api.keys["home-writer"] = made["key"]
        assert api.post("/v1/experiments/home/decisions", "home-writer", json={}).status_code == 200
        listed = api.get("/v1/keys", "home-admin").json()["keys"]
        assert {k["experiment"] for k in listed} == {"home"} and made["id"] in {k["id"] for k in listed}
        assert all("key" not in k and "hash" not in k for k in listed)
        everything = api.get("/v1/keys").json()["keys"]
        assert len(everything) == 5 and {None, "home"} == {k["experiment"] for k in everything}
        unbound_writer = next(k["id"] for k in everything if k["role"] == "writer" and k["experiment"] is None)
        error_of(api.client.delete(f"/v1/keys/{unbound_writer}", headers={"Authorization": f"Bearer {api.keys['home-admin']}"}), 404)
        error_of(api.post(f"/v1/keys/{unbound_writer}/rotate", "home-admin"), 404)
        rotated = api.post(f"/v1/keys/{made['id']}/rotate", "home-admin").json()
        assert rotated["replaces"] == made["id"] and (rotated["role"], rotated["experiment"], rotated["rate_limit"]) \
            == ("writer", "home", 50)
        assert "was revoked" in error_of(api.post("/v1/experiments/home/decisions", "home-writer", json={}), 401)
        api.keys["rotated"] = rotated["key"]
        assert api.post("/v1/experiments/home/decisions", "rotated", json={}).status_code == 200
        revoked = api.client.delete(f"/v1/keys/{rotated['id']}", headers={"Authorization": f"Bearer {api.keys['home-admin']}"})
        assert revoked.status_code == 200 and revoked.json()["revoked"] is not None
        error_of(api.post("/v1/experiments/home/decisions", "rotated", json={}), 401)  # at once in this process
        assert made["id"] not in {k["id"] for k in api.get("/v1/keys").json()["keys"]}
        assert made["id"] in {k["id"] for k in api.get("/v1/keys?revoked=true").json()["keys"]}


def test_a_key_revoked_elsewhere_or_expired_is_refused_within_half_a_second(db_url):
    from qlearn.serve import key_store
    from qlearn.serve.database import Database

    with running_app(db_url, sweep_seconds=0.2) as api:
        api.experiment("ads")
        short = api.post("/v1/keys", json={"role": "reader", "expires_in_seconds": 1.0}).json()
        api.keys["short"] = short["key"]
        assert api.get("/v1/experiments", "short").status_code == 200  # now cached
        assert api.get("/v1/experiments", "reader").status_code == 200
        reader_id = next(k["id"] for k in api.get("/v1/keys").json()["keys"] if k["role"] == "reader"
                         and k["expires"] is None)
        db = Database(db_url)  # another process's revocation: straight in the database
        with db.transaction():
            key_store.revoke_key(db, None, reader_id)
        db.close()
        time.sleep(1.1)
        assert "was revoked" in error_of(api.get("/v1/experiments", "reader"), 401)
        assert "expired at" in error_of(api.get("/v1/experiments", "short"), 401)


def test_unknown_keys_are_not_remembered(api):
    service = api.client.app.state.service
    for i in range(300):
        error_of(api.get("/v1/experiments", f"qlk_unknown-{i}"), 401)
    assert api.get("/v1/experiments", "reader").status_code == 200
    assert len(service.keys) == 1  # only the known key


def cli(args: list[str], cwd) -> tuple[subprocess.CompletedProcess, float, list[str]]:
    """`qlearn serve keys ARGS` in a fresh interpreter: (process, seconds, heavy modules it imported)."""
    script = ("import atexit, json, sys\n"
              "atexit.register(lambda: print('MODULES', json.dumps([m for m in ('jax', 'numpy', 'scipy', 'fastapi') "
              "if m in sys.modules]), file=sys.stderr))\n"
              f"sys.argv = ['qlearn', 'serve', 'keys', *{args!r}]\n"
              "from qlearn.cli import main\n"
              "main()\n")
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", script], cwd=cwd, capture_output=True, text=True, timeout=120, env=env)
    seconds = time.perf_counter() - started
    heavy = json.loads(done.stderr.rsplit("MODULES", 1)[1]) if "MODULES" in done.stderr else ["?"]
    return done, seconds, heavy


def test_cli_key_commands_are_light_and_turn_storage_errors_into_a_sentence(tmp_path):
    db = str(tmp_path / "keys.sqlite")
    created, seconds, heavy = cli(["create", "--db", db, "--role", "writer", "--expires-in", "30d", "--json"], tmp_path)
    assert created.returncode == 0, created.stderr
    assert heavy == [], heavy  # no numpy, JAX, scipy or FastAPI for a key
    made = json.loads(created.stdout)
    assert made["expires"] - made["created"] == pytest.approx(30 * 86400)
    listed, _, _ = cli(["list", "--db", db, "--json"], tmp_path)
    assert [k["id"] for k in json.loads(listed.stdout)["keys"]] == [made["id"]]
    rotated, _, _ = cli(["rotate", made["id"], "--db", db, "--json"], tmp_path)
    new = json.loads(rotated.stdout)
    assert new["replaces"] == made["id"] and new["expires"] == pytest.approx(made["expires"], abs=5)
    revoked, _, _ = cli(["revoke", new["id"], "--db", db], tmp_path)
    assert revoked.returncode == 0 and f"revoked key {new['id']}" in revoked.stdout
    listed, _, _ = cli(["list", "--db", db, "--json"], tmp_path)
    assert json.loads(listed.stdout)["keys"] == []
    for args, phrase in ((["revoke", "0123456789abcdef", "--db", db], "no key with id"),
                         (["create", "--db", db, "--role", "reader", "--experiment", "nope"], "no experiment named"),
                         (["create", "--db", db, "--role", "reader", "--rate-limit", "-1"], "rate_limit"),
                         (["create", "--db", db, "--role", "reader", "--expires-in", "soon"], "not a duration")):
        refused, _, _ = cli(args, tmp_path)
        assert refused.returncode == 2 and phrase in refused.stderr and "Traceback" not in refused.stderr, refused.stderr
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"this is not a database" * 100)
    refused, _, _ = cli(["list", "--db", str(garbage)], tmp_path)
    assert refused.returncode == 2 and "cannot be used now" in refused.stderr and "Traceback" not in refused.stderr
    print(f"qlearn serve keys create: {seconds:.2f} s")
