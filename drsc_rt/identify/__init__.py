"""Identify the user's rig from a logged run (issue 24): ``drsc identify fit`` and ``drsc identify plan``.

    drsc_rt.identify.logs    the logged run: timeseries.csv or a python-can capture with the DBC; its checks
    drsc_rt.identify.fit     the grey-box fit of the plant tables (scipy.optimize.least_squares)
    drsc_rt.identify.plan    an excitation run for the rig, as a scenario
    drsc_rt.identify.cli     the subcommands (registered lazily by drsc_rt.cli)

docs/identify.md describes the method, the outputs and what a log can and cannot identify.
Nothing here is RT-safe.
"""
