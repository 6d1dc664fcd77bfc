"""API keys in the database: create, find, list, revoke and rotate.

Each function is `(db, service, ...)`, run in one transaction (on the service's database thread,
or by `qlearn serve keys`, which passes `service=None`). This module imports no numpy or JAX, so
the CLI's key commands start in a fraction of a second.

Who may manage which key is decided here too (`admin` is the key making the request, None for the
CLI, which has the database itself): an unbound admin manages every key, a bound admin only keys
bound to its own experiment, so no key can ever make a key that opens more than it does.
"""

from __future__ import annotations

import time

from qlearn.serve.keys import (KeyInfo, Refused, authorize_key_scope, check_expiry, check_rate_limit, check_role,
                               key_hash, key_id, new_key)

COLUMNS = "role, experiment, rate_limit, id, expires, revoked"


def find_key(db, service, hashed: str) -> KeyInfo | None:
    """The key stored as `hashed`, revoked or expired ones included (authorize refuses those)."""
    rows = db.query(f"SELECT {COLUMNS} FROM api_keys WHERE hash = ?", (hashed,))
    return KeyInfo(*rows[0]) if rows else None


def public(info: KeyInfo, created: float | None = None) -> dict:
    """A key as listings show it: never the secret, never the hash."""
    return {"id": info.id, "role": info.role, "experiment": info.experiment, "rate_limit": info.rate_limit,
            "created": created, "expires": info.expires, "revoked": info.revoked}


def _check_experiment(db, experiment: str | None) -> None:
    if experiment is not None and not db.query("SELECT 1 FROM experiments WHERE name = ?", (experiment,)):
        raise Refused(404, f"there is no experiment named {experiment!r} to bind the key to; create the "
                           f"experiment first.")


def create_key(db, service, role: str, experiment: str | None = None, rate_limit: float | None = None,
               expires_in_seconds: float | None = None, admin: KeyInfo | None = None) -> dict:
    """A new key: the secret is in this answer only (the database keeps its hash)."""
    check_role(role)
    rate_limit, lifetime = check_rate_limit(rate_limit), check_expiry(expires_in_seconds)
    if admin is not None:
        authorize_key_scope(admin, experiment)
    _check_experiment(db, experiment)
    key, now = new_key(), time.time()
    hashed = key_hash(key)
    expires = None if lifetime is None else now + lifetime
    db.execute("INSERT INTO api_keys (hash, id, role, experiment, created, rate_limit, expires) "
               "VALUES (?, ?, ?, ?, ?, ?, ?)", (hashed, key_id(hashed), role, experiment, now, rate_limit, expires))
    return {"key": key, **public(KeyInfo(role, experiment, rate_limit, key_id(hashed), expires), now)}


def list_keys(db, service, admin: KeyInfo | None = None, include_revoked: bool = False) -> list[dict]:
    """Every key the admin may manage, oldest first."""
    rows = db.query(f"SELECT {COLUMNS}, created FROM api_keys ORDER BY created, id")
    keys = [public(KeyInfo(*row[:6]), row[6]) for row in rows]
    if admin is not None and admin.experiment is not None:
        keys = [k for k in keys if k["experiment"] == admin.experiment]
    return [k for k in keys if include_revoked or k["revoked"] is None]


def _managed(db, admin: KeyInfo | None, public_id: str) -> tuple[str, KeyInfo]:
    """(hash, info) of the key `public_id`, or a 404 (unknown, or outside a bound admin's reach)."""
    rows = db.query(f"SELECT hash, {COLUMNS} FROM api_keys WHERE id = ?", (public_id,))
    info = KeyInfo(*rows[0][1:]) if rows else None
    if info is None or (admin is not None and admin.experiment is not None and info.experiment != admin.experiment):
        raise Refused(404, f"there is no key with id {public_id!r} that this key may manage; list them with "
                           f"GET /v1/keys or qlearn serve keys list.")
    return rows[0][0], info


def revoke_key(db, service, public_id: str, admin: KeyInfo | None = None) -> dict:
    """Revoke a key at once (idempotent: revoking it again changes nothing)."""
    hashed, info = _managed(db, admin, public_id)
    revoked = info.revoked if info.revoked is not None else time.time()
    db.execute("UPDATE api_keys SET revoked = ? WHERE hash = ?", (revoked, hashed))
    if service is not None:
        service.forget_key(hashed)
    return {**public(KeyInfo(info.role, info.experiment, info.rate_limit, info.id, info.expires, revoked))}


def rotate_key(db, service, public_id: str, admin: KeyInfo | None = None) -> dict:
    """A new key with the same role, experiment, rate limit and remaining lifetime; the old one is revoked."""
    _, info = _managed(db, admin, public_id)
    if info.revoked is not None:
        raise Refused(409, f"key {public_id} is revoked already; create a new key instead of rotating it.")
    lifetime = None if info.expires is None else info.expires - time.time()
    if lifetime is not None and lifetime <= 0:
        raise Refused(409, f"key {public_id} has expired; create a new key instead of rotating it.")
    created = create_key(db, service, info.role, info.experiment, info.rate_limit, lifetime, admin)
    revoke_key(db, service, public_id, admin)
    return {**created, "replaces": public_id}
