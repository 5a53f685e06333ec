"""Every generated file of the repository, rewritten or checked by one command. Not RT-safe.

    python -m drsc_rt.regenerate            # rewrites each generated file from its source
    python -m drsc_rt.regenerate --check    # lists the stale ones and exits 1 (a test runs this check)

The files (``GENERATED``), each from the code it is generated from:

    drsc_rt/export/drsc_step.c     the C99 step, translated from drsc_rt._kernels (drsc_rt.export.translate)
    drsc_rt/export/drsc_layout.h   the C structs of drsc_rt.layout's dtypes (drsc_rt.export.header)
    hil/drsc_drive.eds             the drive's EDS, from hil/od.py (hil.files; also ``drsc hil files --out hil``)
    hil/drsc_drive.dbc             the bus's DBC for the drives 1 and 2, from hil/codec.py (hil.files)

Each module keeps its own command too (``python -m drsc_rt.export.translate``, ...); this one runs
them all. A file compares equal when its text does with universal newlines (a checkout with
core.autocrlf may turn cantools' CRLF into LF or back); it is rewritten exactly as generated.
A developer's tool at the top of the house, beside drsc_rt.cli: it reaches drsc_rt.export and hil.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

__all__ = ["GENERATED", "stale", "regenerate", "main"]

ROOT = Path(__file__).resolve().parent.parent


def _step_c() -> str:
    from drsc_rt.export import translate

    return translate.to_c()


def _step_h() -> str:
    from drsc_rt.export import translate

    return translate.to_h()


def _layout_h() -> str:
    from drsc_rt.export import header

    return header.generate_header()


def _eds() -> str:
    from hil import files

    return files.eds_text()


def _dbc() -> str:
    from hil import files

    return files.dbc_text(files.DEFAULT_NODE_IDS)


#: (path from the repository root, the function that generates its text)
GENERATED: tuple[tuple[str, Callable[[], str]], ...] = (
    ("drsc_rt/export/drsc_step.c", _step_c),
    ("drsc_rt/export/drsc_step.h", _step_h),
    ("drsc_rt/export/drsc_layout.h", _layout_h),
    ("hil/drsc_drive.eds", _eds),
    ("hil/drsc_drive.dbc", _dbc),
)


def _current(path: Path, text: str) -> bool:
    try:
        return path.read_text(encoding="utf-8") == text.replace("\r\n", "\n")
    except FileNotFoundError:
        return False


def stale(root: Path = ROOT) -> list[str]:
    """The paths of GENERATED whose file differs from what its source generates now."""
    return [name for name, generate in GENERATED if not _current(root / name, generate())]


def regenerate(root: Path = ROOT) -> list[str]:
    """Rewrite every file of GENERATED that is stale (atomically, exactly as generated); return their paths."""
    from drsc_rt._atomic import atomic_write

    written = []
    for name, generate in GENERATED:
        text = generate()
        if not _current(root / name, text):
            with atomic_write(root / name, encoding="utf-8", newline="") as f:
                f.write(text)
            written.append(name)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m drsc_rt.regenerate", description="Rewrite (or --check) every generated file."
    )
    parser.add_argument("--check", action="store_true", help="list the stale files and exit 1 if any; write nothing")
    args = parser.parse_args(argv)
    if args.check:
        names = stale()
        for name in names:
            print(f"stale: {name}")
        print(f"{len(GENERATED) - len(names)} of {len(GENERATED)} generated files are current")
        return 1 if names else 0
    names = regenerate()
    print(f"rewrote {', '.join(names)}" if names else f"all {len(GENERATED)} generated files were current")
    return 0


if __name__ == "__main__":
    sys.exit(main())
