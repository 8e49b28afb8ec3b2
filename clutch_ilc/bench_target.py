"""The TCU's kernels on the Cortex-M4F target (SPEC §10): toolchain, builds,
QEMU runs and the target bench (`clutch-ilc bench --target`).

Three builds of the one C source in ilc_core/csrc: the Python package
(setup.py), a standalone host runner (gcc -std=c99 -pedantic, also with
sanitizers) and a freestanding Cortex-M4F ELF (the board support of
target/mps2_an386: startup code, linker script, semihosting) run under
`qemu-system-arm -M mps2-an386`.  tests/target/ drives the first two and the
golden vectors; this module builds and runs them, and measures the target's
cost: instructions counted exactly by QEMU (`-singlestep -d exec,nochain`,
every executed instruction is one logged translation block, counted between
two marker functions), flash and static RAM from `arm-none-eabi-size`, stack
depth by painting.  Builds are cached under build/target/ by a hash of their
sources and flags.

Needs a source checkout (target/ and tests/target/ are not installed with
the package) and Debian's gcc-arm-none-eabi and qemu-system-arm.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

from clutch_ilc.errors import ClutchIlcError

ROOT = Path(__file__).resolve().parents[1]
CSRC = ROOT / "ilc_core" / "csrc"
BOARD = ROOT / "target" / "mps2_an386"
RUNNERS = ROOT / "tests" / "target"
CACHE = ROOT / "build" / "target"

#: the kernels' C sources (the fixed-point files contain no floating point)
FIXED_SOURCES = ("q_fixed.c", "q_kernels.c")
BOARD_SOURCES = ("startup.c", "semihost.c", "libc_min.c")
WARN = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off")
ARM_CPU = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
ARM_FLAGS = WARN + ARM_CPU + ("-ffreestanding", "-ffunction-sections", "-fdata-sections")
ARM_LINK = ("-nostdlib", "-Wl,--gc-sections", "-lgcc")
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all")
OPT_LEVELS = ("-O0", "-O2", "-Os")
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-objdump", "arm-none-eabi-nm",
         "qemu-system-arm", "gcc")
INSTALL_HINT = ("the target toolchain is missing: run `make test` as root, or "
                "`sudo apt-get install gcc-arm-none-eabi qemu-system-arm`")
QEMU_ARGS = ("-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
             "-semihosting-config", "enable=on,target=native,chardev=sh0", "-chardev", "stdio,id=sh0")
#: SPEC §10: the clock that turns instructions into time (1 instruction = 1 cycle)
CLOCK_HZ = 168e6


class TargetError(ClutchIlcError, RuntimeError):
    """A target build or run failed (or the toolchain is missing)."""


def missing_tools() -> list[str]:
    return [t for t in TOOLS if shutil.which(t) is None]


def _digest(files, flags) -> str:
    h = hashlib.sha256()
    for f in files:
        f = Path(f)
        h.update(str(f).encode())
        h.update(f.read_bytes())
    h.update("\0".join(flags).encode())
    return h.hexdigest()[:16]


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)


def build(name: str, compiler: str, sources, include_dirs, flags, link_flags=(), *,
          headers=()) -> Path:
    """Compile and link `sources` into CACHE/<hash>/<name>; rebuilt only when a
    source, header or flag changes.  Raises TargetError with the compiler's message."""
    sources = [Path(s) for s in sources]
    deps = sources + [Path(h) for h in headers]
    for d in include_dirs:
        deps += sorted(Path(d).glob("*.h"))
    key = _digest(deps, [compiler, *flags, *link_flags, *map(str, include_dirs)])
    out = CACHE / key / name
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    cmd = [compiler, *flags, *(f"-I{d}" for d in include_dirs), *sources, *link_flags, "-o", tmp]
    res = _run(cmd)
    if res.returncode != 0:
        raise TargetError(f"{name}: build failed: {res.stderr.strip()[:2000]}")
    tmp.replace(out)
    return out


def arm_elf(name: str, sources, include_dirs, opt: str = "-O2", *, headers=(), stack_usage=False) -> Path:
    """A Cortex-M4F ELF with the board support of target/mps2_an386."""
    flags = ARM_FLAGS + (opt,) + (("-fstack-usage",) if stack_usage else ())
    srcs = list(sources) + [BOARD / s for s in BOARD_SOURCES]
    return build(name, "arm-none-eabi-gcc", srcs, [*include_dirs, BOARD], flags,
                 ("-T", str(BOARD / "link.ld"), *ARM_LINK), headers=headers)


def qemu_command(elf: Path, *extra) -> list[str]:
    return ["qemu-system-arm", *QEMU_ARGS, *extra, "-kernel", str(elf)]


def run_qemu(elf: Path, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run an ELF under QEMU; its semihosting output is stdout, its exit code QEMU's."""
    return _run(qemu_command(elf), timeout=timeout)
