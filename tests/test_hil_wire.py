"""A lockstep HIL run's wire, frame for frame, and its figures, as they were before the cyclic paths' speed-ups.

tests/data/lockstep_wire.json.gz was written by tests/data/make_lockstep_wire.py
from the code before issue 25's rewrite of the drive's and the master's cyclic
paths (2026-12-19); its docstring says when to regenerate it. Regenerated 2026-12-24 for the EMCY COB-ID
0x1014 that configure now reads (and the read-back after NMT start too): compared first with the old file,
every frame from SYNC 0 on (its time relative to SYNC 0 included) is the same; before it are 8 frames more
(0x1014's read and read-back, request and answer, per drive) and the two drives' pre-operational heartbeats one frame
earlier among configure's SDO frames.
"""

from __future__ import annotations

import gzip
import importlib.util
import json
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
_spec = importlib.util.spec_from_file_location("make_lockstep_wire", DATA / "make_lockstep_wire.py")
wire = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wire)


@pytest.fixture(scope="module")
def stored():
    with gzip.open(wire.PATH, "rt", encoding="utf-8") as f:
        return json.load(f)


@pytest.mark.parametrize("name", list(wire.CASES))
def test_the_lockstep_wire_and_figures_are_byte_for_byte_the_stored_ones(name, stored, tmp_path):
    now = wire.run_case(name, str(tmp_path))
    want = stored[name]
    assert len(now["frames"]) == len(want["frames"])
    for k, (a, b) in enumerate(zip(now["frames"], want["frames"], strict=True)):
        assert a == b, f"frame {k}: [cob, data, rx, t_us] {a} now, {b} stored"
    assert now["summary"] == want["summary"]
    assert len(want["frames"]) > 1400  # the cases ran (a truncated run would not be a comparison)
