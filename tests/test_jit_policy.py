"""The jit policy (drsc_rt/_jit.py): no NRT in the real-time kernels, so no refcounting and no allocation.

``_nrt=False`` is a numba developer option; these tests are what tells us if
a numba release stops honouring it. Each compiles a fresh, uncached copy of
the kernel so the LLVM IR is there to read (a cache hit has only machine code).
"""

from __future__ import annotations

import re

import numba
import numpy as np
import pytest

from drsc_rt import _kernels, simulation
from drsc_rt._jit import rt_jit
from plant import _kernels as plant_kernels

#: the modules whose numba functions all run inside the real-time loop
RT_MODULES = (_kernels, plant_kernels, simulation)


def _body_of(ir: str, name: str) -> str:
    """The LLVM IR text of the nopython function whose mangled name contains ``name``."""
    for m in re.finditer(r"^define [^\n]*@(\S+?)\(.*?^}$", ir, re.S | re.M):
        mangled = m.group(1)
        if name in mangled and "cpython" not in mangled and "cfunc" not in mangled:
            return m.group(0)
    raise AssertionError(f"no function named like {name!r} in the IR")


@pytest.mark.parametrize(
    ("kernel", "signature", "name"),
    [
        (_kernels.step, _kernels.STEP_SIGNATURE, "4step"),
        (plant_kernels.advance, plant_kernels.ADVANCE_SIGNATURE, "7advance"),
    ],
    ids=["controller.step", "plant.advance"],
)
def test_rt_kernels_have_no_refcounting(kernel, signature, name):
    fresh = rt_jit(signature, cache=False)(kernel.py_func)
    body = _body_of(fresh.inspect_llvm(signature.args), name)
    assert "NRT_" not in body, "an RT kernel calls the numba runtime (refcount atomics per call)"
    # the same source compiled with NRT does call it: the check above can fail
    with_nrt = numba.njit(signature, cache=False, error_model="numpy")(kernel.py_func)
    assert "@NRT_incref" in _body_of(with_nrt.inspect_llvm(signature.args), name)


def test_allocation_in_an_rt_kernel_is_a_compile_error():
    def allocates(n):
        return np.zeros(n).sum()

    with pytest.raises(numba.core.errors.TypingError):
        rt_jit(cache=False)(allocates)(3)
    assert numba.njit(allocates)(3) == 0.0  # it is the policy that refuses it


def test_every_rt_kernel_is_compiled_with_the_policy():
    # the IR test above checks what rt_jit does; this one that every kernel is an rt_jit one
    found = []
    for module in RT_MODULES:
        for name, obj in vars(module).items():
            # a module's own kernels, and what it compiles of another's plain function (simulation's
            # _to_counts: drsc_rt.quantise.to_counts, the frames' rounding hil.codec runs in Python)
            if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.py_func.__module__.startswith("drsc_rt"):
                found.append(f"{module.__name__}.{name}")
                options = obj.targetoptions
                assert options.get("_nrt") is False, f"{module.__name__}.{name} is compiled with NRT"
                assert options.get("error_model") == "numpy", f"{module.__name__}.{name}: not the numpy error model"
    assert {"drsc_rt._kernels.step", "drsc_rt.simulation.simulate_loop", "drsc_rt.simulation._to_counts"} <= set(found)
