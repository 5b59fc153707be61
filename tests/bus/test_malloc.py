"""bus.malloc: the allocator settings for large payloads apply once per process and can be turned off."""

import subprocess
import sys

import pytest

from bus import malloc


def _run(code: str, **env: str) -> str:
    import os
    return subprocess.run([sys.executable, "-c", code], env={**os.environ, **env}, capture_output=True,
                          text=True, timeout=30, check=True).stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")
def test_glibc_accepts_the_settings_once_per_process():
    out = _run("from bus import malloc; print(malloc.tune_for_large_payloads(), malloc.tune_for_large_payloads())")
    assert out == "True True"


def test_turned_off_by_the_environment():
    out = _run("from bus import malloc; print(malloc.tune_for_large_payloads())", MF_MALLOC_TUNE="0")
    assert out == "False"


def test_the_mmap_threshold_covers_the_largest_message():
    from bus.messages import DEFAULT_MAX_BYTES
    assert DEFAULT_MAX_BYTES < malloc.MMAP_THRESHOLD <= 32 * 1024 * 1024  # glibc's ceiling on 64-bit
