"""Whether bfloat16 autocast pays on this machine.

bfloat16 matrix products are fast only where the hardware has them: a CUDA GPU, or a CPU with
AMX-BF16 or AVX512-BF16 (Intel Sapphire Rapids and later, AMD Zen 4 and later). Elsewhere
PyTorch emulates them: on an AMD EPYC without those flags a 1024 x 1024 bf16 product ran at
0.8 GFLOP/s against 61 GFLOP/s in fp32 (one thread), and DCDNet-Att training fell from ~2 to
0.2 pairs/s. So bf16 is used where asked *and* fast; fp32 otherwise (the numbers then differ
from a bf16 run in the last digits).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

#: CPU flags (``/proc/cpuinfo``) with native bfloat16 matrix products
BF16_FLAGS = ("amx_bf16", "avx512_bf16")


@cache
def cpu_has_bf16() -> bool:
    """Whether this CPU reports native bfloat16 matrix products (Linux; False elsewhere)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return any(f in flags for f in BF16_FLAGS)
    return False


def use_bf16(device_type: str, wanted: bool = True) -> bool:
    """bf16 autocast on ``device_type`` (``cpu``/``cuda``): when ``wanted`` and fast there."""
    if not wanted:
        return False
    return device_type == "cuda" or (device_type == "cpu" and cpu_has_bf16())
