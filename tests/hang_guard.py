"""`call_within`: run a call in a daemon thread and fail the test if it hangs (shared test helper)."""

from __future__ import annotations

import threading


def call_within(seconds: float, function, *args, **kwargs) -> dict:
    """function(*args, **kwargs) in a daemon thread: {"value": its result} or {"error": the
    exception it raised}; fails the test if it has not returned within `seconds` (a hang)."""
    outcome = {}

    def target():
        try:
            outcome["value"] = function(*args, **kwargs)
        except BaseException as error:  # noqa: BLE001  (judged by the caller)
            outcome["error"] = error

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    name = getattr(function, "__name__", "the call")
    assert not thread.is_alive(), f"{name} did not return within {seconds} s"
    return outcome
