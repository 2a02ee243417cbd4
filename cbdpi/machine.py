"""What a run asks of the process and the machine, apart from building anything: CPU settings
(glibc's malloc, denormals), the cores it may use, what the hardware has (a C++ compiler for
``torch.compile``, bf16 units), and the seeds."""

from __future__ import annotations

import ctypes
import os
import random
import shutil
import sys

import numpy as np
import torch

from cbdpi.errors import ConfigError


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity: fewer than the machine's under taskset or a
    container's CPU limit), which jobs sharing the machine divide between them."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def tune_cpu() -> None:
    """The process-wide CPU settings the fast path is measured with: ``tune_malloc`` and flushing
    denormal floats to zero.

    Denormals (fp32 magnitudes below 1.2e-38) take x86 cores tens of times longer per operation,
    and training makes them (plausibly saturated sigmoids and underflowing Adam moments); flushed
    to zero (FTZ/DAZ), the values lost are below anything the algorithm can tell from zero. The
    measured gain is in docs/performance.md (``benchmarks/trained_update.py``).

    PyTorch sets the flag on the calling thread, and the OpenMP worker threads copy it when they
    are created, at torch's first multi-threaded operation: call this before that. Where the
    workers already exist, it says so in one warning line (they keep computing denormals).
    """
    tune_malloc()
    torch.set_flush_denormal(True)
    probe = torch.full((1 << 20,), 1e-30) * 1e-10  # 1e-40: denormal, split across the threads
    if bool((probe != 0).any()):
        print(
            "cbdpi: warning: denormals are flushed on this thread only (torch's worker threads existed "
            "already): call cbdpi.machine.tune_cpu() before torch's first multi-threaded operation",
            file=sys.stderr,
        )


def tune_malloc() -> None:
    """Keep freed memory in glibc's heap instead of returning it to the OS after every op.

    The update allocates and frees the same large tensors thousands of times per env step; with
    glibc's defaults each free of a large block is an munmap and each allocation a page-faulting
    mmap. ``M_MMAP_MAX=0`` serves every block from the heap; ``M_TRIM_THRESHOLD`` keeps at most
    1 GiB of free memory at the heap's top and returns the rest to the OS. Both are needed: a
    fixed trim threshold alone turns off glibc's adaptive mmap threshold, so every block over
    128 KiB is mmapped again, and ``M_MMAP_MAX=0`` alone trims the heap's top at 128 KiB,
    faulting it back in at the next update (the page faults and times: docs/performance.md).
    Same as ``MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1073741824``. No-op where
    glibc is absent.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_trim_threshold, m_mmap_max = -1, -4  # from glibc's malloc.h
    libc.mallopt(m_trim_threshold, ctypes.c_int(2**30))  # mallopt takes a C int: at most 2 GiB
    libc.mallopt(m_mmap_max, 0)


def compile_available() -> bool:
    """torch.compile on CPU generates C++: it needs a compiler (CXX, c++, g++ or clang++)."""
    return bool(os.environ.get("CXX") and shutil.which(os.environ["CXX"])) or any(
        shutil.which(name) for name in ("c++", "g++", "clang++")
    )


def bf16_supported(device: torch.device) -> bool:
    """Whether ``device`` has bf16 arithmetic units: AVX512-BF16 or AMX on a CPU, compute
    capability 8.0+ on a GPU. Elsewhere bf16 is emulated, slower than fp32."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported(including_emulation=False)
    cpu = torch.cpu
    checks = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(getattr(cpu, name, lambda: False)() for name in checks)


def seed_everything(seed: int, threads: int | None = None) -> None:
    """Seed torch, numpy and Python's ``random`` with ``seed`` (and set torch's threads), as
    every entry point does before building: the same seed builds the same networks."""
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)
    if threads:
        torch.set_num_threads(threads)


def resolve_device(name: str) -> torch.device:
    """``auto``: the GPU where there is one, else the CPU; ``cuda`` without a GPU is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ConfigError(f"device={name!r}: not a device (auto, cpu, cuda or cuda:N)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r}: CUDA is not available on this machine (use device=cpu or auto)")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"device={name!r}: only cpu and cuda are supported")
    return device


def resolve_compile(cfg) -> bool:
    """``cfg.compile``, falling back to eager (with one warning line) where it cannot work."""
    if cfg.compile and not compile_available():
        print("cbdpi: warning: compile=true needs a C++ compiler and none was found; running eagerly", file=sys.stderr)
        return False
    return bool(cfg.compile)


def resolve_precision(name: str, device: torch.device | str = "cpu") -> str:
    """``precision``, falling back to fp32 (with one warning line) where bf16 has no hardware."""
    device = torch.device(device)
    if name == "bf16" and not bf16_supported(device):
        print(
            f"cbdpi: warning: precision=bf16 needs bf16 units (AVX512-BF16/AMX, or a GPU of compute "
            f"capability 8.0+) and this {device.type} has none; running in fp32",
            file=sys.stderr,
        )
        return "fp32"
    return name
