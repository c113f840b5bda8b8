"""Which tests are ``slow``: the ones CI runs on one Python only.

CI (``.ci/run``) runs the whole suite on Python 3.11 and, side by side on the
machine's second core, the suite without these on 3.13. Each of them takes 15–80 s
and exercises nothing that differs between Python versions beyond what the rest
of the suite already runs on both (MAVSDK, the emulated PX4, hil, the rover link):
they are the stock MAVSDK-Python examples (through mavsdk_server), the bench, the
dask campaigns, the five real-time hil fault runs and the staged install. Run them
anywhere with ``pytest -m slow``; ``pytest`` alone runs everything. A single test may
carry ``@pytest.mark.slow`` itself (the 20 m/s hil landing).
"""

from __future__ import annotations

import pytest

SLOW_MODULES = frozenset(
    {
        "test_mavsdk_examples",
        "test_bench_cli",
        "test_campaign_dask",
        "test_hil_faults",
        "test_deploy",
    }
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        module = getattr(item, "module", None)
        if module is not None and module.__name__.rpartition(".")[2] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
