"""The snapshot file (cognition.recording) the service writes into a run, and the figures drawn from it."""

import json

import numpy as np
import pytest

from cognition.layout import FIELDS
from cognition.recording import SnapshotWriter, read_records
from services.commands import figures, sweep
from services.nodes.cognition import CognitionConfig, CognitionService


def test_records_round_trip_and_a_truncated_tail_is_ignored(tmp_path):
    path = tmp_path / "fields.msgpack"
    w = SnapshotWriter(path)
    for k in range(3):
        w.write(0.1 * k, 1, "infer-goal#1", FIELDS, np.full((len(FIELDS), 64), k, np.float32),
                {"grip": "FG", "transport": None, "placed": None, "cue": "red"}, {"goal": None})
    w.close()
    w.close()                                             # idempotent
    with open(path, "ab") as fh:
        fh.write(path.read_bytes()[:50])                  # a run cut short mid-record
    recs = read_records(path)
    assert [r.t for r in recs] == [0.0, 0.1, 0.2]
    assert recs[2].u.shape == (len(FIELDS), 64) and recs[2].u[0, 0] == 2
    assert recs[0].inputs["grip"] == "FG" and recs[0].label == "infer-goal#1"


def test_the_service_writes_a_snapshot_file_into_the_run_dir(tmp_path):
    cfg = CognitionConfig.from_env({"MF_RUN_DIR": str(tmp_path), "MF_COGNITION_WEIGHTS": str(tmp_path / "w.npz")})
    assert cfg.snapshot_file == str(tmp_path / "cognition" / "fields.msgpack")
    assert CognitionConfig.from_env({"MF_RUN_DIR": str(tmp_path), "MF_COGNITION_SNAPSHOTS": ""}).snapshot_file == ""
    service = CognitionService(cfg)
    service.model.set_grip("FG")
    for k in range(4):
        service._advance(0.05 * (k + 1))
    service.close()
    recs = read_records(cfg.snapshot_file)
    assert len(recs) >= 3 and recs[-1].inputs["grip"] == "FG"
    assert recs[-1].u.max() > recs[0].u.max()            # the STS peak forming


pytest.importorskip("matplotlib")


@pytest.mark.slow
def test_figures_from_a_run_dir_draw_one_figure_per_trial(tmp_path):
    run = tmp_path / "run"
    w = SnapshotWriter(run / "cognition" / "fields.msgpack")
    for trial, label in ((1, "copy-means#1"), (2, "goal-override#1")):
        for k in range(5):
            w.write(trial * 10 + 0.05 * k, trial, label, FIELDS, np.random.default_rng(k).normal(size=(7, 64)),
                    {"grip": "FG" if k > 1 else None, "transport": None, "placed": None, "cue": "red"},
                    {"goal": "high", "t_goal": trial * 10 + 0.1, "grip": "PG", "transport": "AT"})
    w.close()
    written = figures.render_run(run, tmp_path / "out")
    assert [p.name for p in written] == ["run_trial01_copy-means.png", "run_trial02_goal-override.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in written)
    with pytest.raises(FileNotFoundError, match="no field snapshots"):
        figures.render_run(tmp_path / "nothing", tmp_path / "out")


@pytest.mark.parametrize("text, message", [
    ("h", "PARAM=LO:HI"), ("nope=1:2", "unknown parameter"), ("h=1", "LO:HI"), ("h=a:b", "numbers"),
    ("h=2:1", "HI > LO"), ("gated=0:1", "not a number")])
def test_sweep_ranges_are_validated_naming_the_problem(text, message):
    with pytest.raises(ValueError, match=message):
        sweep.parse_range(text)


@pytest.mark.slow
def test_sweep_command_writes_a_table_and_heat_maps(tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    sweep.add_arguments(parser, "sweep")
    args = parser.parse_args(["w_pf_f5=26:26:1", "--out", str(tmp_path), "--json"])
    assert sweep.run(args) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["count"] == 1 and summary["pass"]["all"] == 1.0
    assert (tmp_path / "sweep.csv").read_text().splitlines()[0].startswith("couplings.w_pf_f5,bistable")
    assert (tmp_path / "sweep_all.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "sweep_paper.png").read_bytes()[:4] == b"\x89PNG" and summary["pass"]["paper"] == 1.0
    assert (tmp_path / "sweep.csv").read_text().splitlines()[0].endswith(",all,paper,regime")
