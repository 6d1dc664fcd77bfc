"""The warming threads' order: an experiment's smallest padded size, which its creation waits
for, never queues behind another experiment's larger sizes (the docs' server once answered a
second creation only after the first experiment's every size had compiled)."""

from __future__ import annotations

import threading
import types

from qlearn.serve import service as service_module
from qlearn.serve.learner import BUCKETS


def test_a_new_experiments_first_size_does_not_wait_for_anothers_larger_sizes(monkeypatch):
    larger_started, release = threading.Event(), threading.Event()
    warmed = []

    def fake_warm(runtime, sizes):
        if sizes != BUCKETS[:1]:
            larger_started.set()
            assert release.wait(30), "the test never released the larger sizes"
        warmed.append((runtime.id, sizes))

    monkeypatch.setattr(service_module.Service, "_warm", staticmethod(fake_warm))
    service = service_module.Service(None)
    try:
        first, second = types.SimpleNamespace(id=1), types.SimpleNamespace(id=2)
        service.warm_later(first).result(timeout=30)
        assert larger_started.wait(30)  # the first experiment's larger sizes are compiling now
        service.warm_later(second).result(timeout=30)  # and the second's smallest is done regardless
        assert warmed == [(1, BUCKETS[:1]), (2, BUCKETS[:1])]
        assert service.warm_later(second) is service.warm_later(second)  # once per experiment
        assert not service._filling[1].done()  # what a batch of over 64 decisions waits for
        release.set()
        service._filling[1].result(timeout=30), service._filling[2].result(timeout=30)
        assert sorted(warmed[2:]) == [(1, BUCKETS[1:]), (2, BUCKETS[1:])]  # each still gets its larger sizes
    finally:
        release.set()
        service.stop()
