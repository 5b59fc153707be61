"""`mirrorfield figures` writes one PNG per experiment and the Fig. 3 panels."""

import pytest

from services.commands import figures

pytest.importorskip("matplotlib")


@pytest.mark.slow
def test_figures_are_written_as_png(tmp_path):
    written = figures.render(tmp_path)
    names = {p.name for p in written}
    assert {"fig3_competition_preshaping.png", "exp1_copy_means.png", "exp2_infer_goal.png",
            "exp3_goal_override.png", "decision_times.png"} <= names
    for p in written:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
