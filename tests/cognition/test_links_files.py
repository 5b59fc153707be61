"""Nothing learned is lost: unreadable links are kept and reported by kind, failed saves retried, settings resumed."""

import errno
from pathlib import Path

import pytest

from bus.messages import Decision, TrialStart
from cognition.errors import NoLinks, UnreadableLinks
from services.nodes.cognition import CognitionConfig, CognitionService
from bus.messages import Reinforcement
from tests.cognition.test_service import demonstration, run, scene


def links_rank(path) -> int:
    """The rank of the PFC-PF link stored at `path` (read by a fresh model)."""
    from cognition.model import Model

    model = Model()
    model.load(path)
    return model.weights["PFC-PF"].rank


def learn_once(svc: CognitionService, t0: float) -> None:
    run(svc, [scene(t0)] + demonstration(t0, "PG", "AT", "high")
        + [Reinforcement(t=t0 + 2.2, r=1.0), Reinforcement(t=t0 + 2.7, r=0.0)])


@pytest.fixture
def trained(tmp_path):
    """A links file holding one learned link (what `train` leaves), and its config."""
    cfg = CognitionConfig(weights_path=str(tmp_path / "links.npz"))
    svc = CognitionService(cfg)
    svc.start_trial(TrialStart(trial=1, experiment="train", weights="naive", persist=True))
    learn_once(svc, 0.0)
    assert svc.counters["saves"] == 1
    return cfg


def spoil(path, how: str) -> bytes:
    data = open(path, "rb").read()
    bad = {"empty": b"", "truncated": data[: len(data) // 2], "garbage": b"not a zip file at all"}[how]
    open(path, "wb").write(bad)
    return bad


@pytest.mark.parametrize("how", ["empty", "truncated", "garbage"])
def test_an_unreadable_links_file_is_reported_once_kept_and_never_retrained_over(trained, how, caplog):
    bad = spoil(trained.weights_path, how)
    svc = CognitionService(trained)  # does not crash: starts naive
    assert svc.counters["weights_unreadable"] == 1 and svc.model.weights["PFC-PF"].rank == 0
    assert sum(trained.weights_path in r.getMessage() for r in caplog.records) == 1  # once, with its path
    learn_once(svc, 0.0)  # a learning event with the default persist: refused, the file kept
    assert svc.counters["save_refused"] == 1 and open(trained.weights_path, "rb").read() == bad
    with pytest.raises(UnreadableLinks, match="links.npz"):  # not NoLinks: callers must not retrain over it
        svc.start_trial(TrialStart(trial=2, experiment="infer-goal", weights="links"))
    with pytest.raises(UnreadableLinks):
        svc.start_trial(TrialStart(trial=3, experiment="train", weights="naive", persist=True))
    assert open(trained.weights_path, "rb").read() == bad


def test_a_trial_that_asks_to_overwrite_replaces_an_unreadable_links_file(trained):
    spoil(trained.weights_path, "truncated")
    svc = CognitionService(trained)
    svc.start_trial(TrialStart(trial=1, experiment="train", weights="naive", persist=True, overwrite=True))
    learn_once(svc, 0.0)
    assert svc.counters["saves"] == 1
    assert links_rank(trained.weights_path) == 1  # readable again


def test_no_links_and_unreadable_links_are_different_kinds(tmp_path):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "none.npz")))
    with pytest.raises(NoLinks) as info:
        svc.start_trial(TrialStart(trial=1, experiment="infer-goal", weights="links"))
    assert not isinstance(info.value, UnreadableLinks)


def test_a_failed_save_keeps_the_links_in_memory_and_a_retry_writes_them(trained, monkeypatch):
    import bus.files

    before = open(trained.weights_path, "rb").read()
    svc = CognitionService(trained)
    svc.start_trial(TrialStart(trial=2, experiment="train", weights="naive", persist=True))
    real_replace = bus.files.os.replace

    def disk_full(*_):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(bus.files.os, "replace", disk_full)
    learn_once(svc, 0.0)  # the save fails: reported and counted, nothing raised
    assert svc.counters["save_failed"] == 1 and svc.unsaved
    assert svc.model.weights["PFC-PF"].rank == 1  # what was learned is still held
    assert open(trained.weights_path, "rb").read() == before  # the old file untouched, no temp file left
    assert not [p for p in Path(trained.weights_path).parent.iterdir() if p.name.endswith(".tmp")]
    monkeypatch.setattr(bus.files.os, "replace", real_replace)
    assert svc.save_links() and not svc.unsaved  # the retry (serve() runs it every RETRY_SAVE_S)
    assert links_rank(trained.weights_path) == 1


def test_a_cognition_restarted_mid_trial_resumes_the_trials_settings(trained):
    svc = CognitionService(trained)
    svc.start_trial(TrialStart(trial=4, experiment="infer-goal", weights="links"))
    assert svc.model.weights["PFC-PF"].rank == 1
    assert CognitionService(trained).model.weights["PFC-PF"].rank == 1  # resumed with the links
    started = svc.start_trial(TrialStart(trial=5, experiment="copy-means", weights="naive"))
    restarted = CognitionService(trained)  # the same files: as after a crash during the trial
    assert restarted.model.weights["PFC-PF"].rank == 0  # stays naive, the persisted links are not reloaded
    assert restarted.persist is False
    assert restarted.incarnation != started.incarnation  # and it says it is another process


def test_every_decision_names_the_incarnation_that_acknowledged_the_trial(tmp_path):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    started = svc.start_trial(TrialStart(trial=1, experiment="copy-means", weights="naive"))
    out = run(svc, [scene(0.0)] + demonstration(0.0, "PG", "AT", "high"))
    decisions = [m for m in out if isinstance(m, Decision)]
    assert decisions and {d.incarnation for d in decisions} == {started.incarnation}
    assert started.links == "naive"
