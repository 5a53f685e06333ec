"""The ST export's DRSC_STEP as a shared library: iec2c's C of DIR's DRSC_*.st plus a shim. Not RT-safe.

    path = build("out/st")          # compiles once into the export cache folder, then reuses it
    lib = load("out/st")            # lib.drsc_st_step: drsc_step's C signature (build.STEP_PROTOTYPE)

MATIEC's iec2c (found, or built once, by st_harness/st_tools.sh iec2c) translates DIR/DRSC_*.st alone
into C (POUS.c); that C and the shim this module writes (SHIM) are compiled with the golden's flags
(-std=gnu99 -O2 -ffp-contract=off -fno-fast-math, here with -fPIC -shared) into
``libdrsc_st_<hash>.so`` in build's cache folder (DRSC_EXPORT_CACHE or the per-user temp folder), named
by a hash of the ST source, the shim, iec2c, the compiler and the flags; DIR itself is only read.

The shim's ``drsc_st_step`` takes the flat record buffers of drsc_rt.layout (what the controller's
numpy arrays are) and passes them as iec2c's structs to ``DRSC_STEP`` (EN TRUE): no copy of ours,
because ``drsc_st_layout`` reports sizeof and every offsetof of iec2c's five structs (the field
names upper case, STRUCTS order) and the sizes of its arrays, and ``load`` checks them against this
drsc_rt's layout before any step (``check_layout``). iec2c's DRSC_STEP itself copies its VAR_IN_OUT
records in and back out, as the ST semantics ask.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from drsc_rt.errors import ConfigError
from drsc_rt.export import build as cbuild
from drsc_rt.export.header import STRUCTS, layout_offsets

__all__ = ["CFLAGS", "ST_TOOLS", "find_st", "dimensions", "iec2c", "shim", "build", "load", "check_layout"]

ST_TOOLS = Path(__file__).with_name("st_harness") / "st_tools.sh"

#: as st_tools.sh golden compiles the harness (no -DDRSC_FPE_TRAP: this library runs inside Python)
CFLAGS = ("-std=gnu99", "-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared")

_DIM = {
    "axes": re.compile(r"^\s*DRSC_AXIS_PARAMS_N\s*:\s*ARRAY\[0\.\.(\d+)\]", re.M),
    "segments": re.compile(r"^\s*DRSC_SEGMENT_S\s*:\s*ARRAY\[0\.\.(\d+)\]", re.M),
}


def find_st(folder: Path, what: str) -> Path:
    """The one DRSC_*.st of ``folder``; a one-line ConfigError (starting with ``what``) otherwise."""
    if not folder.is_dir():
        raise ConfigError(f"{what}: {folder} is not a folder (one `drsc export st ... --out DIR` wrote)")
    found = sorted(folder.glob("DRSC_*.st"))
    if len(found) != 1:
        has = "no DRSC_*.st" if not found else f"{len(found)} DRSC_*.st files"
        raise ConfigError(f"{what}: {folder} has {has}; one `drsc export st ... --out DIR` wrote is needed")
    return found[0]


def dimensions(text: str, what: str) -> tuple[int, int]:
    """(axes, path segments) the ST source's DRSC_AXIS_PARAMS_N and DRSC_SEGMENT_S declare."""
    dims = []
    for name, rx in _DIM.items():
        m = rx.search(text)
        if m is None:
            raise ConfigError(f"{what}: the ST source declares no {name} (DRSC_AXIS_PARAMS_N, DRSC_SEGMENT_S)")
        dims.append(int(m.group(1)) + 1)
    return dims[0], dims[1]


def iec2c(what: str) -> Path:
    """iec2c's path from st_tools.sh (it builds iec2c once when MATIEC's source is there)."""
    proc = subprocess.run(["bash", str(ST_TOOLS), "iec2c"], capture_output=True, text=True)
    if proc.returncode != 0 or not proc.stdout.strip():
        why = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise ConfigError(f"{what}: no iec2c (MATIEC) here ({why}); `bash {ST_TOOLS} iec2c` finds or builds it")
    return Path(proc.stdout.strip().splitlines()[-1])


def shim(n_axes: int, n_segments: int) -> str:
    """The C the library adds to iec2c's POUS.c: drsc_st_step and drsc_st_layout."""
    lines = [
        "/* drsc_rt.export.st_lib's shim: DRSC_STEP of iec2c's C on drsc_rt.layout's flat records */",
        '#include "POUS.h"',
        '#include "POUS.c"',
        "#include <stddef.h>",
        "#include <stdint.h>",
        "",
        "TIME __CURRENT_TIME;",
        "BOOL __DEBUG;",
        "",
        f"#define N_AX {n_axes}",
        f"#define N_SEG {n_segments}",
        "#define CAT2(a, b) a##b",
        "#define CAT(a, b) CAT2(a, b)",
        "typedef CAT(__ARRAY_OF_DRSC_AXIS_PARAMS_, N_AX) st_ap_n;",
        "typedef CAT(__ARRAY_OF_DRSC_AXIS_STATE_, N_AX) st_ax_n;",
        "typedef CAT(__ARRAY_OF_DRSC_SEGMENT_, N_SEG) st_seg_n;",
        "typedef CAT(__ARRAY_OF_LREAL_, N_AX) st_lreal_n;",
        "",
        "/* drsc_step's arguments; lengths other than the export's: DRSC_FAULT_BAD_ARGUMENT, nothing stepped */",
        "int64_t drsc_st_step(void *params, void *ap, int64_t n_ap, void *seg, int64_t n_seg, void *state,",
        "                     void *ax, int64_t n_ax, double *x_meas, int64_t n_x, double *y_cmd, int64_t n_y)",
        "{",
        "    if (n_ap != N_AX || n_ax != N_AX || n_x != N_AX || n_y != N_AX || n_seg != N_SEG)",
        f"        return {_bad_argument()};",
        "    return DRSC_STEP(1, NULL, (DRSC_CTRL_PARAMS *)params, (st_ap_n *)ap, (st_seg_n *)seg,",
        "                     (DRSC_CTRL_STATE *)state, (st_ax_n *)ax, (st_lreal_n *)x_meas, (st_lreal_n *)y_cmd);",
        "}",
        "",
        "/* sizeof then every offsetof of the five structs (header.layout_offsets' order), then the axes,",
        "   the segments and sizeof of the four arrays; returns how many */",
        "int64_t drsc_st_layout(int64_t *out)",
        "{",
        "    int64_t k = 0;",
    ]
    for cname, dt in STRUCTS:
        st = cname.upper()
        lines.append(f"    out[k++] = (int64_t)sizeof({st});")
        lines.extend(f"    out[k++] = (int64_t)offsetof({st}, {f.upper()});" for f in dt.names)
    lines += [
        "    out[k++] = N_AX;",
        "    out[k++] = N_SEG;",
        *(f"    out[k++] = (int64_t)sizeof({t});" for t in ("st_ap_n", "st_seg_n", "st_ax_n", "st_lreal_n")),
        "    return k;",
        "}",
        "",
    ]
    return "\n".join(lines)


def _bad_argument() -> int:
    from drsc_rt.faults import FAULT_BAD_ARGUMENT

    return int(FAULT_BAD_ARGUMENT)


def _compile(exe: Path, cc: str, source: Path, c_shim: str, work: Path, out: Path, what: str) -> None:
    """iec2c on ``source`` into work/c, then the shim with POUS.c into the library ``out``."""
    (work / "c").mkdir()
    proc = subprocess.run(
        [str(exe), "-I", str(exe.parent / "lib"), "-T", str(work / "c"), str(source)], capture_output=True, text=True
    )
    if proc.returncode != 0:
        first = next((ln for ln in (proc.stdout + proc.stderr).splitlines() if "error" in ln.lower()), "")
        raise ConfigError(f"{what}: iec2c refused {source.name}: {first.strip() or 'exit ' + str(proc.returncode)}")
    (work / "drsc_st_shim.c").write_text(c_shim, encoding="utf-8")
    cmd = [cc, *CFLAGS, "-I", str(exe.parent / "lib" / "C"), "-I", str(work / "c"), str(work / "drsc_st_shim.c")]
    proc = subprocess.run([*cmd, "-o", str(out), "-lm"], capture_output=True, text=True)
    if proc.returncode != 0:
        first = next((ln for ln in proc.stderr.splitlines() if "error" in ln), proc.stderr.strip()[:200])
        raise ConfigError(f"{what}: iec2c's C of {source.name} did not compile: {first.strip()}")


def build(folder: str | os.PathLike, what: str = "st_lib", cache_dir: str | os.PathLike | None = None) -> Path:
    """Path of the shared library of ``folder``'s DRSC_*.st (built now unless cached). One-line errors."""
    source = find_st(Path(folder), what)
    text = source.read_text(encoding="utf-8")
    n_axes, n_segments = dimensions(text, what)
    cc = cbuild.find_compiler()
    if cc is None:
        raise ConfigError(f"{what}: no C compiler found (set CC or install gcc/clang)")
    exe = iec2c(what)
    c_shim = shim(n_axes, n_segments)
    digest = hashlib.sha256()
    for part in (text.encode(), c_shim.encode(), str(exe).encode(), cc.encode(), " ".join(CFLAGS).encode()):
        digest.update(part)
    out_dir = Path(cache_dir) if cache_dir is not None else cbuild.default_cache_dir()
    tag = digest.hexdigest()[:16]
    suffix = ".dylib" if sys.platform == "darwin" else ".so"
    lib = out_dir / f"libdrsc_st_{tag}{suffix}"
    if lib.exists():
        return lib
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = lib.with_name(f"{lib.stem}.{os.getpid()}.tmp{suffix}")
    with tempfile.TemporaryDirectory(prefix=f"st_{tag}.", dir=out_dir) as work:  # iec2c's C, the shim
        _compile(exe, cc, source, c_shim, Path(work), tmp, what)
    os.replace(tmp, lib)  # atomic: a concurrent build never loads a half-written file
    return lib


def check_layout(lib: ctypes.CDLL, what: str) -> tuple[int, int]:
    """(axes, segments) of the library; a ConfigError when its structs are not drsc_rt.layout's bytes."""
    import numpy as np

    from drsc_rt import layout

    out = np.zeros(4096, dtype=np.int64)
    n = lib.drsc_st_layout(out.ctypes.data)
    want = layout_offsets()
    got = [int(v) for v in out[:n]]
    n_axes, n_seg = got[len(want) : len(want) + 2] if n == len(want) + 6 else (0, 0)
    sizes = [n_axes * layout.AXIS_PARAMS.itemsize, n_seg * layout.SEGMENT.itemsize,
             n_axes * layout.AXIS_STATE.itemsize, n_axes * 8]  # fmt: skip
    if got[: len(want)] != want or got[len(want) + 2 :] != sizes:
        raise ConfigError(
            f"{what}: iec2c's structs of this ST are not this drsc_rt's layout (an export of another version): "
            "export it again with this drsc_rt"
        )
    return n_axes, n_seg


def load(folder: str | os.PathLike, what: str = "st_lib", cache_dir: str | os.PathLike | None = None) -> ctypes.CDLL:
    """The library of ``folder`` with drsc_st_step's argument types set, its layout checked; ``lib.dims``."""
    lib = ctypes.CDLL(str(build(folder, what, cache_dir)))
    lib.drsc_st_step.argtypes = cbuild.STEP_ARGTYPES
    lib.drsc_st_step.restype = ctypes.c_int64
    lib.drsc_st_layout.argtypes = [ctypes.c_void_p]
    lib.drsc_st_layout.restype = ctypes.c_int64
    lib.dims = check_layout(lib, what)
    return lib
