"""Figures of the fields over a sequence (issue 16): from the model, and from a run's snapshot file."""

import numpy as np
import pytest

from cognition.layout import FIELDS
from cognition.recording import SnapshotWriter
from services.commands import figures

pytest.importorskip("matplotlib")

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_sequence_figures_from_the_model(tmp_path):
    written = figures.render_sequence(tmp_path)
    assert [p.name for p in written] == ["seq_train.png", "seq_infer.png", "seq_order.png"]
    for p in written:
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 10_000


def test_a_runs_sequence_trial_is_drawn_with_its_acts(tmp_path):
    run = tmp_path / "run"
    writer = SnapshotWriter(run / "cognition" / "fields.msgpack")
    rng = np.random.default_rng(0)
    for i in range(40):
        act = 0 if i < 20 else 1
        acts = [{"act": 0, "object": "red", "goal": "high", "grip": "PG", "transport": "AT", "chain": "PG-AT",
                 "complete": True},
                {"act": 1, "object": "blue" if act else None, "goal": "low" if act else None, "grip": None,
                 "transport": None, "chain": None, "complete": False}]
        writer.write(i * 0.05, 1, "sequence-order#1", FIELDS, rng.normal(-12, 1, (len(FIELDS), 64)),
                     {"grip": None, "transport": None, "placed": None, "cue": "red"},
                     {"goal": "high", "grip": "PG", "transport": "AT", "chain": "PG-AT", "complete": True,
                      "act": act, "acts": acts})
    writer.close()
    written = figures.render_run(run, tmp_path / "out")
    assert [p.name for p in written] == ["run_trial01_sequence-order.png"]
    assert written[0].read_bytes()[:8] == PNG
