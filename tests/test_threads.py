"""``core.threads``: one bake process's thread budget, and its share under ``--workers``."""

from addon.core import threads
from addon.core.io import image_io
from addon.core.receivers import footprints


def test_the_budget_is_the_cores_capped_or_the_variable(monkeypatch):
    monkeypatch.delenv(threads.THREADS_VARIABLE, raising=False)
    monkeypatch.setattr(threads, "machine_cores", lambda: 6)
    assert threads.thread_budget(2) == 2 and threads.thread_budget(8) == 6
    monkeypatch.setenv(threads.THREADS_VARIABLE, "1")
    assert threads.thread_budget(2) == 1
    assert image_io.thread_count() == 1 and footprints.deposit_threads() == 1  # both parts obey it
    for junk in ("0", "-3", "two", ""):
        monkeypatch.setenv(threads.THREADS_VARIABLE, junk)
        assert threads.thread_budget(4) == 4  # ignored: the cores decide


def test_workers_share_the_cores(monkeypatch):
    monkeypatch.setattr(threads, "machine_cores", lambda: 8)
    assert [threads.worker_threads(n) for n in (1, 2, 3, 8, 16)] == [8, 4, 2, 1, 1]
