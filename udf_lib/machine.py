"""What the CPU at hand can do: its model, vector units and bfloat16 matrix units.

Timings in udf are compared only within one run on one machine, and every benchmark table
states the CPU: an AVX2 laptop and a server with AVX-512 and AMX (bf16 tiles) differ by far more
than any change to the code. :func:`cpu_description` is what ``udf info`` prints.
"""
from __future__ import annotations

import platform
from pathlib import Path

__all__ = ["cpu_description", "parse_cpuinfo"]

_CPUINFO = Path("/proc/cpuinfo")


def parse_cpuinfo(text: str) -> tuple[str, set[str]]:
    """The model name and the feature flags of the first processor of a ``/proc/cpuinfo``
    text (Linux); ``("", set())`` where the text has neither."""
    model, flags = "", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if key == "model name" and not model:
            model = value.strip()
        elif key in ("flags", "features") and not flags:
            flags = set(value.split())
    return model, flags


def cpu_description() -> dict[str, object]:
    """``{"model", "torch_capability", "avx2", "avx512", "avx512_bf16", "amx", "native_bf16"}``:
    the CPU model, the vector level torch dispatches to (``AVX2``, ``AVX512``, ``DEFAULT``), the
    flags the kernel reports, and whether bf16 matrix products run in hardware (AVX512-BF16 or
    AMX tiles, as torch sees it; elsewhere bf16 autocast is emulated and slower than float32)."""
    import torch

    try:
        model, flags = parse_cpuinfo(_CPUINFO.read_text())
    except OSError:
        model, flags = "", set()
    capability = getattr(torch.backends.cpu, "get_cpu_capability", lambda: "unknown")()
    native = any(getattr(torch.cpu, name, lambda: False)()
                 for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"))
    return {"model": model or platform.processor() or platform.machine(),
            "torch_capability": capability,
            "avx2": "avx2" in flags,
            "avx512": any(f.startswith("avx512") for f in flags),
            "avx512_bf16": "avx512_bf16" in flags,
            "amx": any(f.startswith("amx") for f in flags),
            "native_bf16": bool(native)}
