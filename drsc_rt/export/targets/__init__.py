"""Build and run the golden test of an exported DRSC C library on ARM targets under qemu.

    python -m drsc_rt.export.targets DIR [--target aarch64|armhf|cortex-m7 ...] [--figures] [--json]
    python -m drsc_rt.export.targets --standin path1 --out DIR     # an export before `drsc export c`

DIR is what ``drsc export c`` writes (drsc.h, drsc_step.c, drsc_params.c, test/golden_*.csv). Each
target compiles drsc_step.c, drsc_params.c, the golden data as a C array (``golden.golden_c``) and
``main_golden.c`` with ``-O2 -std=c99 -ffp-contract=off -Wall -Wextra -Werror -pedantic`` and runs it:

* ``aarch64``: aarch64-linux-gnu-gcc -static, run by qemu-aarch64 (Linux user mode);
* ``armhf``: arm-linux-gnueabihf-gcc -static, run by qemu-arm;
* ``cortex-m7``: arm-none-eabi-gcc -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb with newlib's
  semihosting (--specs=rdimon.specs) and this folder's startup.c and link.ld, run bare metal by
  qemu-system-arm -M mps2-an500 -semihosting; the verdict comes over semihosting, the status
  through SYS_EXIT_EXTENDED.

The golden data are compiled in, not read from files: a bare-metal M7 has no file system (semihosting
file I/O exists only under a debugger or qemu, not on a board in the field), and the host compiler
converts the C99 hex-float literals exactly, so no target-side text parser is part of the proof.

``--figures`` adds, per target: the ELF's and the objects' sizes (``size``), the static stack of
drsc_instance_step (``-fstack-usage`` summed over the call graph read from the disassembly), the
measured stack (painted below main, deepest word the steps wrote; cortex-m7), and the instructions per
step counted by qemu (``-singlestep -d exec,nochain``: one logged translation block per guest
instruction, so every executed instruction is one log line; the lines whose function is in the step's
call graph are counted, split at each entry of drsc_instance_step). qemu does not model cycles.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

from .golden import golden_c, read_golden, standin_export

__all__ = [
    "TARGETS",
    "TARGET_DIR",
    "Target",
    "missing_tools",
    "run_golden",
    "figures",
    "standin_export",
    "M7_STEP_INSTRUCTIONS_MAX",
    "M7_STEP_NO_PLAN_INSTRUCTIONS_MAX",
]

TARGET_DIR = Path(__file__).parent
COMMON_FLAGS = ("-O2", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-pedantic")
M7_FLAGS = ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb")
RUN_TIMEOUT_S = 120
#: flash the compiled-in golden data may take on a bare-metal target (link.ld has 4 MiB; the rest: the
#: program, newlib and semihosting): 2 axes fit 55 000 ticks, 3 axes 42 000
BARE_METAL_GOLDEN_BYTES = 3_500_000
#: The documented bound of drsc_instance_step on the Cortex-M7 (gcc 12.2 -O2, fpv5-d16), instructions per
#: step without a new command to plan, over every such tick of the adversarial timing trace
#: (drsc_rt.export.fault_trace.adversarial_export: a 512-point table 500 cells ahead of l = 0, resets at
#: rest and of faults, bad values, commands with bad limits, every option on): measured 450 to 1823 with
#: commanded motion in the kernel (1565 before it, when the bound was 1800; docs/deploy.md); the forward
#: walk of the table cell before issue 23 took 15936
M7_STEP_NO_PLAN_INSTRUCTIONS_MAX = 2000
#: ... and of a step that plans a command (a move's profile: MV_BISECT = 60 bisection steps, each a
#: candidate profile of up to 8 phases; or a brake): measured 34430 at most over the adversarial trace's
#: commands (from rest, mid-move, reversing, limits at the ends of [MV_LIMIT_MIN, MV_LIMIT_MAX]); the
#: bound of any step, the one the drsc.h timing promise quotes
M7_STEP_INSTRUCTIONS_MAX = 40000
#: the planner's functions in drsc_step.c (static; gcc may suffix them .constprop.0): a step in which one
#: ran planned a command (a move's profile or a brake)
PLAN_FUNCTIONS = frozenset({"mv_plan", "mv_brake", "mv_vel_change", "mv_member"})


@dataclass(frozen=True)
class Target:
    name: str
    prefix: str  # binutils/gcc prefix
    arch_flags: tuple[str, ...]
    link_flags: tuple[str, ...]
    runner: tuple[str, ...]  # the command before the program
    bare_metal: bool = False
    packages: tuple[str, ...] = ()

    @property
    def cc(self) -> str:
        return self.prefix + "gcc"

    def tools(self) -> list[str]:
        return [self.cc, self.prefix + "size", self.prefix + "objdump", self.runner[0]]


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("aarch64", "aarch64-linux-gnu-", (), ("-static",), ("qemu-aarch64",),
               packages=("gcc-aarch64-linux-gnu", "libc6-dev-arm64-cross", "qemu-user")),
        Target("armhf", "arm-linux-gnueabihf-", (), ("-static",), ("qemu-arm",),
               packages=("gcc-arm-linux-gnueabihf", "libc6-dev-armhf-cross", "qemu-user")),
        Target("cortex-m7", "arm-none-eabi-", M7_FLAGS,
               ("--specs=rdimon.specs", "-nostartfiles", "-T", str(TARGET_DIR / "link.ld")),
               ("qemu-system-arm", "-M", "mps2-an500", "-nographic", "-semihosting", "-kernel"),
               bare_metal=True, packages=("gcc-arm-none-eabi", "libnewlib-arm-none-eabi", "qemu-system-arm")),
    )
}  # fmt: skip


def missing_tools(target: Target) -> list[str]:
    """The commands this target needs that are not on PATH (empty: it can run)."""
    missing = [t for t in target.tools() if shutil.which(t) is None]
    if target.bare_metal and not missing:
        probe = subprocess.run([target.cc, "-print-file-name=rdimon.specs"], capture_output=True, text=True)
        if not Path(probe.stdout.strip()).is_file():
            missing.append("rdimon.specs (libnewlib-arm-none-eabi)")
    return missing


@dataclass
class Result:
    target: str
    passed: bool
    status: int | None
    output: str
    command: list[str]
    elf: Path | None = None
    figures: dict = field(default_factory=dict)


class BuildError(RuntimeError):
    pass


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


#: drsc_fpe.h, the floating-point exception check of the golden tests (the copy every export gets)
FPE_DIR = TARGET_DIR.parent / "templates" / "test"


def _includes(export_dir: Path) -> list[str]:
    inc = ["-I", str(export_dir), "-I", str(TARGET_DIR), "-I", str(FPE_DIR)]
    if (export_dir / "include").is_dir():
        inc += ["-I", str(export_dir / "include")]
    return inc


def _sources(export_dir: Path) -> list[Path]:
    found = []
    for name in ("drsc_step.c", "drsc_params.c"):
        hits = [export_dir / name, export_dir / "src" / name]
        hit = next((h for h in hits if h.is_file()), None)
        if hit is None:
            raise BuildError(f"{export_dir} has no {name}")
        found.append(hit)
    return found


VARIANTS = ("compiled-in", "files")


def build(
    export_dir: Path, target: Target, work: Path, *defines: str, tag: str = "", variant: str = "compiled-in"
) -> Path:
    """The golden test's executable for ``target`` in ``work``. Raises BuildError with the compiler's words.

    variant "compiled-in": main_golden.c with the golden data as a C array (golden_data.c);
    "files": the export's own test/test_golden.c, which reads test/golden_*.csv (on the Cortex-M7
    through newlib's semihosting file I/O, relative to qemu's working directory)."""
    work.mkdir(parents=True, exist_ok=True)
    if variant == "files":
        main_src = export_dir / "test" / "test_golden.c"
        if not main_src.is_file():
            raise BuildError(f"{export_dir} has no test/test_golden.c (a stand-in export has none)")
        srcs = [*_sources(export_dir), main_src]
        tag = f"{tag}_files"
    else:
        # written from this export's CSVs every build: a work folder used for another export before
        # held that export's golden (it was reused when present, and the golden failed)
        gdata = work / "golden_data.c"
        g = read_golden(export_dir)
        data_bytes = g.n_ticks * (8 * (2 * g.n_axes + 2) + 8)
        if target.bare_metal and data_bytes > BARE_METAL_GOLDEN_BYTES:
            raise BuildError(
                f"{target.name}: the compiled-in golden of {g.n_ticks} ticks x {g.n_axes} axes needs "
                f"{data_bytes} B of flash, more than {BARE_METAL_GOLDEN_BYTES} (link.ld: 4 MiB); "
                "run the files variant (the CSVs over semihosting)"
            )
        text = golden_c(g)
        if not gdata.is_file() or gdata.read_text() != text:
            gdata.write_text(text)
        srcs = [*_sources(export_dir), gdata, TARGET_DIR / "main_golden.c"]
    if target.bare_metal:
        srcs.insert(0, TARGET_DIR / "startup.c")
    out = work / f"golden_{target.name}{tag}{'.elf' if target.bare_metal else ''}"
    cmd = [target.cc, *target.arch_flags, *COMMON_FLAGS, *_includes(export_dir), *defines,
           *map(str, srcs), *target.link_flags, "-lm", "-o", str(out)]  # fmt: skip
    proc = _run(cmd)
    if proc.returncode != 0:
        raise BuildError(f"{target.name}: {' '.join(cmd)}\n{proc.stderr.strip()}")
    return out


def run_golden(export_dir: str | Path, target: Target | str, work: str | Path | None = None,
               variant: str = "compiled-in") -> Result:  # fmt: skip
    """Build and run the golden test on ``target``; ``passed`` only when it printed PASS and exited 0."""
    target = TARGETS[target] if isinstance(target, str) else target
    export_dir = Path(export_dir).resolve()
    # resolved: the program runs in export_dir (the files variant reads test/ from there)
    work = Path(work).resolve() if work is not None else Path(tempfile.mkdtemp(prefix=f"drsc_{target.name}_"))
    try:
        elf = build(export_dir, target, work, variant=variant)
    except BuildError as e:
        return Result(target.name, False, None, str(e), [])
    cmd = [*target.runner, str(elf)]
    try:
        proc = _run(cmd, timeout=RUN_TIMEOUT_S, cwd=export_dir)  # "files": test/golden_*.csv from here
    except subprocess.TimeoutExpired:
        return Result(target.name, False, None, f"timed out after {RUN_TIMEOUT_S} s", cmd, elf)
    out = proc.stdout + proc.stderr
    passed = proc.returncode == 0 and "golden: PASS" in proc.stdout
    return Result(target.name, passed, proc.returncode, out.strip(), cmd, elf)


# ----------------------------------------------------------------------------------------------- figures


def sizes(target: Target, path: Path) -> dict:
    """text/data/bss of an ELF or object (Berkeley format of ``size``), flash = text + data, RAM = data + bss."""
    proc = _run([target.prefix + "size", str(path)])
    text, data, bss = (int(v) for v in proc.stdout.splitlines()[1].split()[:3])
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss}


def _objects(export_dir: Path, target: Target, work: Path) -> dict[str, Path]:
    """drsc_step.o and drsc_params.o compiled alone with -fstack-usage (their .su next to them)."""
    objs = {}
    for src in _sources(export_dir):
        obj = work / f"{src.stem}_{target.name}.o"
        cmd = [target.cc, *target.arch_flags, *COMMON_FLAGS, *_includes(export_dir), "-fstack-usage",
               "-c", str(src), "-o", str(obj)]  # fmt: skip
        proc = _run(cmd)
        if proc.returncode != 0:
            raise BuildError(proc.stderr)
        objs[src.stem] = obj
    return objs


_FUNC = re.compile(r"^[0-9a-f]+ <([^>]+)>:$")
_CALL = re.compile(r"\s(?:bl|blx|b|b\.w|b\.n)\s+[0-9a-f]+ <([^>+]+)>")  # a direct call or a tail call


def disassemble(target: Target, elf: Path) -> dict[str, list[tuple[int, str, str]]]:
    """Every function of the ELF: its instructions as (address, mnemonic, operands)."""
    funcs: dict[str, list[tuple[int, str, str]]] = {}
    current = None
    for line in _run([target.prefix + "objdump", "-d", "--no-show-raw-insn", str(elf)]).stdout.splitlines():
        m = _FUNC.match(line)
        if m:
            current = funcs.setdefault(m.group(1), [])
            continue
        parts = line.split("\t")
        if current is not None and len(parts) >= 2 and parts[0].strip().endswith(":"):
            try:
                addr = int(parts[0].strip()[:-1], 16)
            except ValueError:
                continue
            current.append((addr, parts[1].strip(), parts[2].strip() if len(parts) > 2 else ""))
    return funcs


def call_graph(disasm: dict[str, list[tuple[int, str, str]]]) -> dict[str, set[str]]:
    """Direct calls (and tail calls: a branch to another function's start) of every function."""
    graph: dict[str, set[str]] = {}
    for name, insns in disasm.items():
        graph[name] = set()
        for _addr, mnem, ops in insns:
            c = _CALL.search(f" {mnem} {ops}")
            if c and c.group(1) != name:
                graph[name].add(c.group(1))
    return graph


_REGS = re.compile(r"\{([^}]*)\}")


def _reg_count(ops: str) -> int:
    m = _REGS.search(ops)
    if not m:
        return 0
    n = 0
    for part in m.group(1).split(","):
        part = part.strip()
        if "-" in part:  # d8-d9
            a, b = (int(re.sub(r"\D", "", x)) for x in part.split("-"))
            n += b - a + 1
        elif part:
            n += 1
    return n


def prologue_frame(insns: list[tuple[int, str, str]]) -> int:
    """Upper bound of a function's stack frame read from its instructions (for code without a .su: the
    C library's): every push/stmdb sp!/vpush, sub sp and pre-indexed store to sp, summed."""
    total = 0
    for _addr, mnem, ops in insns:
        m = mnem.split(".")[0]
        if m == "push" or (m == "stmdb" and ops.startswith("sp!")):
            total += 4 * _reg_count(ops)
        elif m == "vpush":
            total += 8 * _reg_count(ops)  # d registers (fpv5-d16 saves d8-d15)
        elif m == "sub" and re.match(r"sp,\s*(sp,\s*)?#", ops):
            total += int(ops.rsplit("#", 1)[1].split()[0], 0)
        elif m.startswith("st") and re.search(r"\[sp, #-(\w+)\]!", ops):  # str/strd/stp pre-indexed
            total += int(re.search(r"\[sp, #-(\w+)\]!", ops).group(1), 0)
    return total


#: division-by-zero handlers of the ARM EABI: the step's one integer division is ``% n`` by the number of
#: axes, which the step checks (>= 2) before, so they are never on its path (on armhf glibc's handler
#: raises SIGFPE through abort(): kept out of the stack bound and the call graph)
UNREACHABLE = frozenset({"__aeabi_idiv0", "__aeabi_ldiv0"})


def closure(graph: dict[str, set[str]], root: str) -> set[str]:
    seen, todo = set(), [root]
    while todo:
        f = todo.pop()
        if f not in seen and f not in UNREACHABLE:
            seen.add(f)
            todo.extend(graph.get(f, ()))
    return seen


def _su(paths) -> dict[str, int]:
    out = {}
    for p in paths:
        if p.exists():
            for line in p.read_text().splitlines():
                loc, size, _kind = line.rsplit("\t", 2)
                out[loc.rsplit(":", 1)[-1]] = int(size)
    return out


def static_stack(graph: dict[str, set[str]], frames: dict[str, int], root: str) -> tuple[int, list[str]]:
    """The deepest sum of frames along a call path from root (recursion, absent here, would be cut), and
    that path."""

    def deepest(f: str, stack: tuple[str, ...]) -> tuple[int, list[str]]:
        best, path = 0, []
        for g in graph.get(f, ()):
            if g in stack or g in UNREACHABLE:
                continue
            d, p = deepest(g, (*stack, g))
            if d > best:
                best, path = d, p
        return frames.get(f, 0) + best, [f, *path]

    return deepest(root, (root,))


_TRACE = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/[0-9a-f]+/[0-9a-f]+\] (\S+)")


def count_instructions(
    target: Target,
    elf: Path,
    entry: str,
    funcs: set[str],
    entry_addr: int,
    mnemonics: dict[int, str] | None = None,
    plan_funcs: frozenset[str] = frozenset(),
) -> dict:
    """Run the ELF under qemu with one instruction per translation block and the exec log into a FIFO;
    count the executed instructions of ``funcs`` per call of ``entry`` (split where pc == entry_addr).

    A call in which a function of ``plan_funcs`` ran is a step that plans (a command's profile or a
    brake): ``plan`` and ``no_plan`` give min/mean/max of each kind (``steps`` 0: none of that kind)."""
    with tempfile.TemporaryDirectory() as tmp:
        fifo = Path(tmp) / "exec.log"
        os.mkfifo(fifo)
        per_step: list[int] = []
        planned: list[bool] = []
        total = [0]
        per_pc: dict[int, int] = {}
        per_func: dict[str, int] = {}

        def reader():
            # inside: from the entry of ``entry`` until main runs again (its caller): the library functions
            # of the call graph (memmove, __aeabi_l2d, ...) that main's printf calls after the last step
            # are not counted in it (they were: 900 instructions more in the last step)
            cur, plans, inside = None, False, False
            with open(fifo, errors="replace") as f:
                for line in f:
                    total[0] += 1
                    m = _TRACE.match(line)
                    if not m:
                        continue
                    pc, sym = int(m.group(1), 16), m.group(2)
                    if pc == entry_addr and sym == entry:
                        if cur is not None:
                            per_step.append(cur)
                            planned.append(plans)
                        cur, plans, inside = 0, False, True
                    elif sym == "main":
                        inside = False
                    if inside and sym in funcs:
                        cur += 1
                        plans = plans or sym in plan_funcs
                        per_pc[pc] = per_pc.get(pc, 0) + 1
                        per_func[sym] = per_func.get(sym, 0) + 1
            if cur is not None:
                per_step.append(cur)
                planned.append(plans)

        t = threading.Thread(target=reader)
        t.start()
        runner = list(target.runner)
        cmd = [runner[0], "-singlestep", "-d", "exec,nochain", "-D", str(fifo), *runner[1:], str(elf)]
        try:
            proc = _run(cmd, timeout=RUN_TIMEOUT_S * 3)
        finally:
            t.join(timeout=60)
    if not per_step:
        return {"error": f"no call of {entry} seen", "command": " ".join(cmd)}
    mix: dict[str, float] = {}
    for pc, n in per_pc.items():
        key = (mnemonics or {}).get(pc, "?")
        mix[key] = mix.get(key, 0) + n / len(per_step)

    def kind(plans: bool) -> dict:
        ticks = [k for k, p in enumerate(planned) if p == plans]
        if not ticks:
            return {"steps": 0}
        counts = [per_step[k] for k in ticks]
        worst = max(ticks, key=lambda k: per_step[k])
        return {"steps": len(counts), "min": min(counts), "mean": sum(counts) / len(counts), "max": max(counts),
                "max_at_step": worst}  # fmt: skip

    return {
        "plan": kind(True),
        "no_plan": kind(False),
        "per_step_by_function": {f: n / len(per_step) for f, n in sorted(per_func.items(), key=lambda kv: -kv[1])},
        "per_step_mnemonics": dict(sorted(mix.items(), key=lambda kv: -kv[1])),
        "steps": len(per_step),
        "per_step_mean": sum(per_step) / len(per_step),
        "per_step_min": min(per_step),
        "per_step_max": max(per_step),
        "first_step": per_step[0],
        "guest_instructions_total": total[0],
        "status": proc.returncode,
        "command": " ".join(cmd),
    }


def _symbol(target: Target, elf: Path, name: str) -> int:
    for line in _run([target.prefix + "nm", str(elf)]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == name:
            return int(parts[0], 16) & ~1  # thumb bit
    raise BuildError(f"{name} not in {elf}")


def _symbol_size(target: Target, elf: Path, name: str) -> int | None:
    for line in _run([target.prefix + "nm", "-S", str(elf)]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] == name:
            return int(parts[1], 16)
    return None


def figures(export_dir: str | Path, target: Target | str, work: str | Path, *, count: bool = True) -> dict:
    """Sizes, stack and instructions per step of the golden test on ``target`` (see the module docstring)."""
    target = TARGETS[target] if isinstance(target, str) else target
    export_dir, work = Path(export_dir).resolve(), Path(work).resolve()
    elf = build(export_dir, target, work)
    objs = _objects(export_dir, target, work)
    fig: dict = {"elf": sizes(target, elf), **{f"{k}.o": sizes(target, o) for k, o in objs.items()}}
    fig["instance_bytes"] = _symbol_size(target, elf, "inst")
    disasm = disassemble(target, elf)
    graph = call_graph(disasm)
    step_funcs = closure(graph, "drsc_instance_step")
    su = _su(o.with_suffix(".su") for o in objs.values())
    frames = {f: su[f] if f in su else prologue_frame(disasm.get(f, [])) for f in step_funcs}
    total, path = static_stack(graph, frames, "drsc_instance_step")
    fig["stack_static"] = {"bytes": total, "path": path, "frames": {f: frames[f] for f in path},
                           "from_su": sorted(f for f in step_funcs if f in su),
                           "from_disassembly": sorted(f for f in step_funcs if f not in su)}  # fmt: skip
    fig["step_call_graph"] = sorted(step_funcs)
    if target.bare_metal:
        painted = build(export_dir, target, work, "-DGOLDEN_STACK_PAINT=8192", tag="_paint")
        proc = _run([*target.runner, str(painted)], timeout=RUN_TIMEOUT_S)
        m = re.search(r"used by the steps: (\d+) bytes", proc.stdout)
        fig["stack_measured"] = int(m.group(1)) if m else proc.stdout.strip()
    if count:
        entry = _symbol(target, elf, "drsc_instance_step")
        mnem = {a: m for f in step_funcs for a, m, _ops in disasm.get(f, [])}
        plan = frozenset(f for f in step_funcs if f.split(".")[0] in PLAN_FUNCTIONS)
        fig["instructions"] = count_instructions(target, elf, "drsc_instance_step", step_funcs, entry, mnem, plan)
    return fig
