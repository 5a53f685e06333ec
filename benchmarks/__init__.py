"""Latency and throughput benchmarks of drsc_rt (pytest-benchmark); run with ``python3 -m benchmarks``.

See docs/benchmarks.md for the command, the figures and the latest table.
"""
