"""bf16 autocast only where the hardware runs it natively."""

import pytest

from bagreg.models import precision


@pytest.mark.parametrize(
    "flags, fast",
    [
        ("fpu sse avx2 avx512f", False),
        ("fpu avx512f avx512_bf16", True),
        ("amx_bf16 amx_tile", True),
    ],
)
def test_bf16_follows_the_cpu_flags(monkeypatch, tmp_path, flags, fast):
    info = tmp_path / "cpuinfo"
    info.write_text(f"processor\t: 0\nflags\t\t: {flags}\n")
    real = precision.Path

    monkeypatch.setattr(precision, "Path", lambda p: info if p == "/proc/cpuinfo" else real(p))
    precision.cpu_has_bf16.cache_clear()
    try:
        assert precision.use_bf16("cpu") is fast
        assert precision.use_bf16("cpu", wanted=False) is False
        assert precision.use_bf16("cuda") is True
    finally:
        precision.cpu_has_bf16.cache_clear()
