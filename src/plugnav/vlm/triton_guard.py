"""Keep triton from loading next to Mesa's LLVM, which crashes the process.

Measured here (torch 2.15 CUDA wheel, triton from PyPI, Mesa llvmpipe with libLLVM-15): once the embedded simulator
has rendered in a process, Mesa's ``libLLVM`` is mapped, and importing ``triton`` (which transformers triggers
through ``torch._dynamo`` when it imports its generation code) dies with a segmentation fault in
``triton._C.libtriton``, a clash between the two LLVM builds. Importing triton first and rendering later works.
Generation needs no triton, so when Mesa's LLVM is already mapped and triton is not yet imported, triton is marked
unimportable for this process (torch then treats it as absent: no ``torch.compile`` GPU kernels, which plugnav
does not use).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

MAPS = Path("/proc/self/maps")  # Linux: the shared objects mapped into this process
MESA_LLVM = "libLLVM"  # Mesa's llvmpipe links the system libLLVM-<version>.so

logger = logging.getLogger(__name__)


def block_triton_if_mesa_llvm_loaded() -> bool:
    """Make ``import triton`` fail in this process when it would crash; True when it did so."""
    if "triton" in sys.modules:
        return False  # already imported (before any rendering): nothing to protect
    try:
        maps = MAPS.read_text()
    except OSError:
        return False  # not Linux, or no procfs: the clash was only seen with Mesa on Linux
    if MESA_LLVM not in maps:
        return False
    sys.modules["triton"] = None  # type: ignore[assignment]  # `import triton` now raises ImportError
    logger.info("Mesa's libLLVM is loaded (the simulator rendered here): triton disabled in this process")
    return True
