"""What the accelerator is and what it can do: name, peak memory, copy bandwidth (the GPU check's yardsticks).

Every function answers on the CPU too (no GPU: ``cuda`` false, memory 0), so the check's smoke mode runs the
same code.
"""

from __future__ import annotations

import time
from typing import Any

from plugnav._optional import require

FEATURE = "the GPU check"
COPY_BYTES = 1 << 30  # 1 GiB buffer per device-to-device copy: large enough to reach the card's bandwidth
COPY_REPEATS = 10


def _torch() -> Any:
    return require("torch", feature=FEATURE)


def cuda_available() -> bool:
    """Whether torch sees a CUDA device."""
    return bool(_torch().cuda.is_available())


def describe() -> dict[str, Any]:
    """The device's name, memory and the software that drives it (for the result's header)."""
    torch = _torch()
    out: dict[str, Any] = {"torch": torch.__version__, "cuda": torch.cuda.is_available()}
    transformers = require("transformers", feature=FEATURE)
    out["transformers"] = transformers.__version__
    if torch.cuda.is_available():
        props = torch.cuda.get_device_properties(0)
        out.update(
            {
                "gpu": props.name,
                "gpu_memory_gib": props.total_memory / 2**30,
                "gpu_multiprocessors": props.multi_processor_count,
                "cuda_version": torch.version.cuda,
            }
        )
    return out


def reset_peak_memory() -> None:
    """Start a new peak-memory window (no-op on the CPU)."""
    torch = _torch()
    if torch.cuda.is_available():
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()


def peak_memory_gib() -> float:
    """GPU memory allocated at most since the last :func:`reset_peak_memory`, GiB; 0.0 on the CPU."""
    torch = _torch()
    if not torch.cuda.is_available():
        return 0.0
    torch.cuda.synchronize()
    return torch.cuda.max_memory_allocated() / 2**30


def copy_bandwidth_gbs(n_bytes: int = COPY_BYTES, repeats: int = COPY_REPEATS) -> float:
    """Device-to-device copy rate, GB/s counting bytes read and written (the decode roofline's bandwidth).

    On the CPU the same copy measures main memory, with a buffer 16 times smaller.
    """
    torch = _torch()
    cuda = torch.cuda.is_available()
    n_bytes = n_bytes if cuda else n_bytes // 16
    device = "cuda" if cuda else "cpu"
    src = torch.empty(n_bytes, dtype=torch.uint8, device=device)
    dst = torch.empty_like(src)
    dst.copy_(src)  # warm-up: first-touch page faults and lazy allocation out of the timing
    if cuda:
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(repeats):
        dst.copy_(src)
    if cuda:
        torch.cuda.synchronize()
    seconds = time.perf_counter() - start
    del src, dst
    return 2 * n_bytes * repeats / seconds / 1e9


def parameter_bytes(model: Any) -> int:
    """Bytes of a loaded model's parameters, as stored (what one decoding step reads)."""
    inner = getattr(model, "model", model)  # HFVisionLanguageModel keeps the transformers model as .model
    return int(sum(p.numel() * p.element_size() for p in inner.parameters()))


def release_memory() -> None:
    """Return cached GPU blocks after a stage dropped its model (no-op on the CPU)."""
    import gc

    gc.collect()
    torch = _torch()
    if torch.cuda.is_available():
        torch.cuda.empty_cache()
