"""What the panel shows between redraws: the bake running now and the last finished one.

Module state, not scene data: a running bake and its report are not saved with the .blend.
"""

from __future__ import annotations

from typing import Any

_running: Any = None  # bake_thread.BakeThread while the modal bake runs
_last_report: Any = None  # bake_scene.BakeReport of the last finished bake


def running_bake():
    return _running


def set_running(thread) -> None:
    global _running
    _running = thread


def last_report():
    return _last_report


def set_last_report(report) -> None:
    global _last_report
    _last_report = report


_self_test: list = []  # core.selftest.SelfTestResult of the last self-test, one per device


def self_test() -> list:
    """The last self-test's results (also shown where the preferences are unavailable)."""
    return list(_self_test)


def set_self_test(results) -> None:
    _self_test[:] = list(results)
