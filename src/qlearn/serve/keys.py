"""API keys: roles, hashing, who may do what, and a per-key rate limit.

A key is 32 random bytes (`secrets.token_urlsafe`), shown once and stored only as its SHA-256.
A slow password hash (bcrypt, scrypt) guards guessable human passwords; a 256-bit random key
cannot be guessed, so one fast hash is enough and keeps the per-request check cheap.

Roles nest: an admin may do everything, a writer decides, rewards and reads, a reader only
reads statistics and logs. A key may be bound to one experiment; it then opens no other, and a
bound admin manages only keys bound to that same experiment (it can never make an unbound one).
Each key has a public id (the first 16 hex digits of its hash: listing and revoking name it, the
secret itself is never shown again), an optional expiry, and a revocation time once revoked.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import secrets
import threading
import time

from qlearn.errors import QlearnError

ROLES = ("reader", "writer", "admin")  # each includes the rights of those before it
PREFIX = "qlk_"
ID_LENGTH = 16  # hex digits of the hash that make a key's public id
MAX_RATE_LIMIT = 1e6  # requests a second: far above what one process answers
MAX_EXPIRY_SECONDS = 10 * 365.25 * 86400.0


@dataclasses.dataclass(frozen=True)
class KeyInfo:
    """What a key may do: its role, the one experiment it is bound to (None: all), its rate limit,
    and its public id, expiry and revocation (Unix seconds; None: never)."""

    role: str
    experiment: str | None = None
    rate_limit: float | None = None
    id: str = ""
    expires: float | None = None
    revoked: float | None = None


class Refused(QlearnError):
    """A request the service refuses, with its HTTP status and one sentence."""

    def __init__(self, status: int, message: str, headers: dict | None = None):
        super().__init__(message)
        self.status = status
        self.headers = headers or {}


class Warming(Refused):
    """A 503 for work on an experiment whose programs are still compiling here; the HTTP shell
    waits for them (`Service.until_warm`) and submits the work again rather than answer it."""

    def __init__(self, experiment: str):
        super().__init__(503, f"experiment {experiment!r} is warming up (compiling its programs); retry in 1 s.",
                         {"Retry-After": "1"})
        self.experiment = experiment


def new_key() -> str:
    """A fresh random API key."""
    return PREFIX + secrets.token_urlsafe(32)


def key_hash(key: str) -> str:
    """The SHA-256 (hex) a key is stored and looked up as."""
    return hashlib.sha256(key.encode()).hexdigest()


def key_id(hashed: str) -> str:
    """A key's public id: the start of its hash (the secret cannot be recovered from it)."""
    return hashed[:ID_LENGTH]


def _positive(value, most: float) -> bool:
    """Whether `value` is a number (not a boolean), finite, above 0 and at most `most`."""
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) \
        and 0 < value <= most


def check_rate_limit(rate: float | None) -> float | None:
    """A key's own rate limit: None (the server's) or a finite number of requests a second above 0."""
    if rate is not None and not _positive(rate, MAX_RATE_LIMIT):
        raise Refused(422, f"rate_limit must be a number of requests a second above 0 and at most "
                           f"{MAX_RATE_LIMIT:,.0f}, got {rate!r}; leave it out for the server's limit.")
    return None if rate is None else float(rate)


def check_expiry(seconds: float | None) -> float | None:
    """A key's lifetime in seconds from now: None (no expiry) or a finite number above 0, up to 10 years."""
    if seconds is not None and not _positive(seconds, MAX_EXPIRY_SECONDS):
        raise Refused(422, f"expires_in_seconds must be above 0 and at most ten years ({MAX_EXPIRY_SECONDS:,.0f}), "
                           f"got {seconds!r}; leave it out for a key that does not expire.")
    return None if seconds is None else float(seconds)


def check_role(role: str) -> str:
    if role not in ROLES:
        raise Refused(422, f"role {role!r} is not one of admin, writer, reader.")
    return role


def bearer(header: str | None) -> str:
    """The key in an `Authorization: Bearer KEY` header, or a 401."""
    if not header:
        raise Refused(401, "this endpoint needs an API key: send the header Authorization: Bearer KEY.",
                      {"WWW-Authenticate": "Bearer"})
    scheme, _, key = header.partition(" ")
    if scheme.lower() != "bearer" or not key.strip():
        raise Refused(401, "the Authorization header must read Bearer KEY.", {"WWW-Authenticate": "Bearer"})
    return key.strip()


def authorize(info: KeyInfo | None, needed: str, experiment: str | None = None) -> None:
    """Raise 401 for an unknown key, 403 for a lower role or another experiment's key."""
    if info is None:
        raise Refused(401, "the API key is not known to this service; create one with qlearn serve keys create.",
                      {"WWW-Authenticate": "Bearer"})
    if info.revoked is not None:
        raise Refused(401, f"the API key {info.id} was revoked; ask an admin for a new one.",
                      {"WWW-Authenticate": "Bearer"})
    if info.expires is not None and time.time() >= info.expires:
        raise Refused(401, f"the API key {info.id} expired at {_utc(info.expires)}; ask an admin for a new one.",
                      {"WWW-Authenticate": "Bearer"})
    if ROLES.index(info.role) < ROLES.index(needed):
        raise Refused(403, f"a {info.role} key cannot do this; it needs a {needed} key.")
    if info.experiment is not None and experiment != info.experiment:
        target = f"experiment {experiment!r}" if experiment else "every experiment"
        raise Refused(403, f"this key is bound to experiment {info.experiment!r} and cannot touch {target}.")


def _utc(seconds: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(seconds))


def authorize_key_scope(info: KeyInfo, experiment: str | None) -> None:
    """A 403 unless the admin `info` may manage keys bound to `experiment` (None: unbound keys):
    an unbound admin manages every key, a bound one only keys bound to its own experiment."""
    if info.experiment is not None and experiment != info.experiment:
        target = f"experiment {experiment!r}" if experiment else "no experiment (an unbound key)"
        raise Refused(403, f"this admin key is bound to experiment {info.experiment!r}; it manages only keys bound "
                           f"to it, not keys for {target}.")


class RateLimiter:
    """A token bucket per key: `rate` requests a second on average, bursts of up to one second's worth.

    Per server process: with N processes a key may reach N times the rate.
    """

    def __init__(self, default_rate: float):
        self.default_rate = default_rate
        self._buckets: dict[str, list[float]] = {}
        self._lock = threading.Lock()

    def take(self, key_id: str, rate: float | None, cost: int = 1) -> None:
        """Spend `cost` tokens of this key's bucket, or raise 429 with the seconds to wait."""
        rate = self.default_rate if rate is None else rate
        if rate <= 0:  # 0: unlimited
            return
        cost = min(cost, rate)  # a batch larger than one second's worth waits for a full bucket
        now = time.monotonic()
        with self._lock:
            tokens, last = self._buckets.get(key_id, (rate, now))
            tokens = min(rate, tokens + (now - last) * rate)
            if tokens < cost:
                self._buckets[key_id] = [tokens, now]
                wait = (cost - tokens) / rate
                raise Refused(429, f"this key's rate limit of {rate:g} requests a second is used up; retry in "
                                   f"{wait:.2f} s.", {"Retry-After": str(max(1, round(wait)))})
            self._buckets[key_id] = [tokens - cost, now]
