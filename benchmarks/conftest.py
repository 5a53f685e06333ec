"""Benchmark session setup: the numba cache folder and shared fixtures.

Every benchmark records ``benchmark.extra_info["figure"]`` (and the numbers
the figure needs); benchmarks/report.py turns the pytest-benchmark JSON into
the table of figures and the ratio guards. Run with ``python3 -m benchmarks``.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_bench")

import pytest  # noqa: E402

from drsc_rt.export import build  # noqa: E402


@pytest.fixture(scope="session")
def clib():
    """The C reference (compiled at -O2), or skip when there is no C compiler."""
    if build.find_compiler() is None:
        pytest.skip("no C compiler (set CC or install gcc): the C reference cannot be built")
    return build.load()
