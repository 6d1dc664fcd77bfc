"""`--env-arg KEY=VALUE`: the env's own options, typed from its constructor's signature."""

from __future__ import annotations

import ast
import inspect
from typing import Any

import qlearn.cli._api as _api
from qlearn.cli.common import errors
from qlearn.errors import QlearnError

MAP_EXAMPLE = "--env-arg desc=SFFF,FHFH,FFFH,HFFG"


def canonical_env_id(env: str, say: bool) -> str:
    """The id Gymnasium knows today for an old one (Taxi-v2 -> Taxi-v4), said once on stderr, so
    that the run folder, its record, the tables and `qlearn runs` all name the same env."""
    canonical = _api.ENV_ALIASES.get(env, env)
    if say and canonical != env:
        errors.print(f"{env} is {canonical} in Gymnasium; using {canonical}.", highlight=False)
    return canonical


def env_signature(env_id: str) -> inspect.Signature | None:
    """The keyword arguments an env id accepts (native constructor or Gymnasium entry point)."""
    constructor = _api.native_env_constructor(env_id)
    if constructor is not None:
        return inspect.signature(constructor)
    try:
        import gymnasium

        entry = gymnasium.spec(env_id).entry_point
        if isinstance(entry, str):
            module, name = entry.split(":")
            entry = getattr(__import__(module, fromlist=[name]), name)
        return inspect.signature(entry)
    except Exception:  # an unknown id is reported by make() with close matches
        return None


def parse_rows(text: str, name: str) -> list[str]:
    """A map's rows: `SFFF,FHFH` or a Python list / tuple of strings such as `["SFFF", "FHFH"]`."""
    if not text.lstrip().startswith(("[", "(")):
        return [part.strip() for part in text.split(",")]
    try:
        rows = ast.literal_eval(text)
    except (SyntaxError, ValueError):
        rows = None
    if not isinstance(rows, (list, tuple)) or not all(isinstance(row, str) for row in rows):
        raise QlearnError(f"--env-arg {name}={text} is not a list of map rows; write them comma-separated, "
                          f"e.g. {MAP_EXAMPLE}.")
    return list(rows)


def parse_value(text: str, default: Any, name: str) -> Any:
    """`text` as the type of the parameter's default (bool, int, float, list of rows, ...)."""
    lowered = text.strip().lower()
    if isinstance(default, bool) or lowered in ("true", "false"):
        if lowered in ("true", "1", "yes", "false", "0", "no"):
            return lowered in ("true", "1", "yes")
        raise QlearnError(f"--env-arg {name}={text} needs true or false.")
    if lowered in ("none", "null"):
        return None
    if isinstance(default, (list, tuple)) or name == "desc":
        return parse_rows(text, name)
    for kind in (int, float):
        if isinstance(default, kind) or default is None:
            try:
                return kind(text)
            except ValueError:
                if isinstance(default, kind):
                    raise QlearnError(f"--env-arg {name}={text} needs a {kind.__name__}.") from None
    return text


def parse_env_args(env_id: str, pairs: list[str]) -> dict[str, Any]:
    """`KEY=VALUE` strings typed from the env's own signature."""
    if not pairs:
        return {}
    signature = env_signature(env_id)
    parameters = dict(signature.parameters) if signature else {}
    parsed = {}
    for pair in pairs:
        if "=" not in pair:
            raise QlearnError(f"--env-arg {pair!r} is not KEY=VALUE; e.g. --env-arg is_slippery=false.")
        key, text = pair.split("=", 1)
        key = key.strip()
        if parameters and key not in parameters and key != "max_episode_steps":
            allowed = ", ".join(n for n in parameters if n not in ("self", "render_mode"))
            raise QlearnError(f"{env_id} has no option {key!r}; its options are {allowed}.")
        default = parameters[key].default if key in parameters else None
        if key == "max_episode_steps":  # a count or none, whatever marker the env uses as its default
            default = None
        parsed[key] = parse_value(text, None if default is inspect.Parameter.empty else default, key)
    return parsed
