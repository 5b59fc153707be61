"""The cognition benchmark reports the agreed keys (figures are not asserted: timing is the bench's job)."""

from services.bench import cognition as bench_cognition


def test_bench_reports_every_key_with_sane_values():
    figures = bench_cognition.measure(quick=True)
    for key in ("us_per_step", "sites", "ns_per_site_step", "reference_us_per_step", "speedup_vs_reference",
                "decision_wall_ms"):
        assert figures[key] > 0, key
    assert figures["sites"] == 7 * 64
    assert abs(figures["ns_per_site_step"] - figures["us_per_step"] * 1e3 / figures["sites"]) < 0.1
    assert figures["batch"] > 0 and figures["batched_ns_per_site_step"] > 0
    assert figures["batched_matches_single"] is True
