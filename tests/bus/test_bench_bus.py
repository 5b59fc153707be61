"""`mirrorfield bench bus` smoke test: one quick side-by-side run yields every figure (no timing assertions)."""

import math

import pytest

from services.bench import bus as bench_bus

REQUIRED = ["raw_p50_us", "bus_p50_us", "bus_p99_us", "overhead_ratio_p50", "bus_msgs_per_s",
            "raw_p50_us_300kb", "bus_p50_us_300kb", "raw_asyncio_p50_us", "raw_msgs_per_s",
            "overhead_ratio_p50_vs_raw_asyncio", "bus_p50_us_300kb_shm", "ratio_300kb_shm_vs_raw_tcp",
            "raw_shm_p50_us_300kb", "bus_cpu_us_per_rt", "raw_asyncio_cpu_us_per_rt", "cpu_ratio_vs_raw_asyncio",
            "raw_asyncio_wait_for_p50_us", "overhead_ratio_p50_vs_raw_asyncio_wait_for"]


@pytest.mark.slow
def test_quick_bench_reports_every_figure():
    figures = bench_bus.measure(quick=True)
    for key in REQUIRED:
        assert isinstance(figures[key], (int, float)) and math.isfinite(figures[key]) and figures[key] > 0, key
    assert figures["overhead_ratio_p50"] == pytest.approx(figures["bus_p50_us"] / figures["raw_p50_us"], rel=0.01)
    assert 80 <= figures["small_bytes"] <= 120 and figures["large_bytes"] >= 300_000
    assert figures["ratio_300kb_shm_vs_raw_tcp"] == pytest.approx(
        figures["bus_p50_us_300kb_shm"] / figures["raw_p50_us_300kb"], rel=0.01)
    # the shared-memory figure is what it says: the frames went both ways through shared memory
    assert figures["bus_shm_frames_sent"] >= figures["round_trips_large"]
    assert figures["bus_shm_frames_received"] >= figures["round_trips_large"]
