"""The same arithmetic on every x86-64 CPU, so that a seed gives the same handovers and trials everywhere.

A handover is chaotic: the contact physics turns a change in the last bit of one number into a different episode,
and a learning trial into a different trial (tests/test_determinism.py shows it). Two libraries pick their machine
code by the CPU they find when numpy is imported, and so round differently from one CPU type to the next:

- OpenBLAS, behind numpy's and scipy's matrix products and factorisations, chooses a kernel per CPU family
  (Haswell, SkylakeX, Zen, ...). Each kernel orders its multiply-adds differently. On one machine the paper's
  initial policy at 0.1 m/s (seed 0) peaks at 38.915 N with the Haswell kernel and at 38.942 N with the Nehalem
  one; its trials differ from there on.
- numpy runs some of its loops (sin, cos, exp, ...) with AVX-512 code where the CPU has it.

Importing :mod:`handover_tutorial` before numpy therefore asks both for code that every x86-64 CPU with AVX2 and
FMA runs alike (Intel since 2013, AMD since 2015): OpenBLAS's Haswell kernel (``OPENBLAS_CORETYPE``) and, from
numpy 2.4 on, numpy without its AVX-512 loops (``NPY_DISABLE_CPU_FEATURES``). The matrix work of this package
is small, so the cost in speed is small too. Nothing is changed:

- when numpy was imported first (too late: the libraries have chosen already; a RuntimeWarning says so);
- when you set either variable yourself (yours wins);
- on CPUs without AVX2 and FMA, or that are not x86-64 (their arithmetic differs anyway);
- outside Linux, where no ``/proc/cpuinfo`` tells which flags the CPU has before numpy is imported (other
  builds of pybullet and numpy there round differently in any case);
- when ``HANDOVER_TUTORIAL_NATIVE_ARITHMETIC=1`` asks for each CPU's own fastest code.

:func:`describe` says what is in force; the experiment's summary, every benchmark and ``episode --json`` record
it. The same versions of numpy, scipy and pybullet matter as much as the CPU: ``make`` installs the ones in
``constraints.txt``.
"""

from __future__ import annotations

import os
import platform
import sys
import warnings

#: OpenBLAS's kernel for every x86-64 CPU with AVX2 and FMA.
OPENBLAS_KERNEL = "Haswell"
#: numpy's dispatched AVX-512 code paths as numpy 2.4 names them. Earlier releases name them otherwise (AVX512F,
#: AVX512_SKX, ...) and warn about names they do not dispatch, so their AVX-512 paths are left alone; features
#: the CPU lacks are ignored.
NUMPY_DISABLED = "X86_V4 AVX512_ICL AVX512_SPR"
NUMPY_NAMES_SINCE = (2, 4)
#: Said once when numpy came first on a CPU where the pinning would have applied.
LATE_WARNING = ("numpy was imported before handover_tutorial, so the arithmetic is not pinned: the same seed can "
                "give other handovers and trials on another CPU type. Import handover_tutorial first (see "
                "handover_tutorial/arithmetic.py); HANDOVER_TUTORIAL_NATIVE_ARITHMETIC=1 silences this.")
#: The spellings of "yes" that the package's switches in the environment accept (any case, spaces ignored).
YES = frozenset({"1", "true", "yes", "on"})
#: Set to 1 for each CPU's own (fastest) code paths.
OPT_OUT = "HANDOVER_TUTORIAL_NATIVE_ARITHMETIC"


def env_flag(name: str) -> bool:
    """True when the environment variable ``name`` says yes (1, true, yes or on); unset or anything else: False."""
    return os.environ.get(name, "").strip().lower() in YES


def _cpu_flags() -> set[str]:
    """The CPU's feature flags as Linux lists them (empty where /proc/cpuinfo does not exist)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _pin() -> str:
    """Ask for the common code paths if it is not too late; returns why it did or did not."""
    if env_flag(OPT_OUT):
        return f"not pinned: {OPT_OUT} is set"
    if platform.machine().lower() not in {"x86_64", "amd64"}:
        return f"not pinned: a {platform.machine()} CPU"
    flags = _cpu_flags()
    if not flags:  # Windows and macOS: no /proc/cpuinfo to read the flags from before numpy is imported
        return "not pinned: no /proc/cpuinfo lists the CPU's flags (the pinning is made on Linux only)"
    if not {"avx2", "fma"} <= flags:
        return "not pinned: the CPU lacks AVX2 or FMA"
    if "numpy" in sys.modules:
        if "OPENBLAS_CORETYPE" not in os.environ:  # the one choice that matters on every numpy: say it was missed
            warnings.warn(LATE_WARNING, RuntimeWarning, stacklevel=3)
        return "not pinned: numpy was imported before handover_tutorial"
    os.environ.setdefault("OPENBLAS_CORETYPE", OPENBLAS_KERNEL)
    if _numpy_version() >= NUMPY_NAMES_SINCE:
        os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", NUMPY_DISABLED)
    return "pinned"


def _numpy_version() -> tuple[int, int]:
    """The installed numpy's (major, minor), read from its metadata without importing it."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        major, minor = version("numpy").split(".")[:2]
        return int(major), int("".join(ch for ch in minor if ch.isdigit()) or 0)
    except (PackageNotFoundError, ValueError):
        return (0, 0)


#: What importing the package did: "pinned", or "not pinned: <why>".
STATUS = _pin()


def describe() -> dict:
    """What is in force in this process: the pinning's status, OpenBLAS's kernel and numpy's version, as
    JSON-ready strings. Imports numpy (and threadpoolctl, to ask OpenBLAS)."""
    import numpy as np
    from threadpoolctl import threadpool_info

    openblas = [lib for lib in threadpool_info() if lib.get("internal_api") == "openblas"]
    kernels = sorted({str(lib.get("architecture")) for lib in openblas})
    return {
        "status": STATUS,
        "openblas_kernel": ", ".join(kernels) or "no OpenBLAS loaded",
        "numpy_disabled_features": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
        "numpy": np.__version__,
        "machine": platform.machine(),
    }
