"""Telemetry: where the data goes is chosen from the environment, and a saved recording reads back."""

import pytest
import rerun.chunk

from services.telemetry.sink import Telemetry, TelemetryConfig


def test_config_from_env_defaults_to_off_and_to_hub_when_a_url_is_given():
    assert TelemetryConfig.from_env({}).mode == "off"
    cfg = TelemetryConfig.from_env({"MF_RERUN_URL": "rerun+http://127.0.0.1:9876/proxy", "MF_RUN_ID": "r7"})
    assert (cfg.mode, cfg.run_id) == ("hub", "r7")


@pytest.mark.parametrize(
    "env, word",
    [({"MF_RERUN": "loud"}, "MF_RERUN"), ({"MF_RERUN": "hub"}, "MF_RERUN_URL"), ({"MF_RERUN": "file"}, "MF_RERUN_SAVE")],
)
def test_bad_config_names_the_variable(env, word):
    with pytest.raises(ValueError, match=word):
        TelemetryConfig.from_env(env)


def test_off_is_a_no_op():
    tel = Telemetry(TelemetryConfig(), "test")
    tel.scalar("x", 1.0, t=0.0)
    tel.close()
    assert not tel.enabled


def test_file_recording_reads_back_with_the_logged_entities(tmp_path):
    path = tmp_path / "run.rrd"
    tel = Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id="r1"), "test")
    for i in range(3):
        tel.scalar("cognition/pfc/max", 0.5 * i, t=0.1 * i)
    tel.event("trial/events", "decided", t=0.3)
    tel.close()
    tel.close()  # idempotent
    paths = {chunk.entity_path for chunk in rerun.chunk.RrdReader(path).stream()}
    assert {"/cognition/pfc/max", "/trial/events"} <= paths


def test_from_env_is_a_context_manager_that_closes(tmp_path, monkeypatch):
    path = tmp_path / "svc.rrd"
    monkeypatch.setenv("MF_RERUN", "file")
    monkeypatch.setenv("MF_RERUN_SAVE", str(path))
    with Telemetry.from_env("svc") as tel:
        assert tel.enabled and tel.service == "svc"
        tel.scalar("svc/x", 1.0, t=0.0)
    assert not tel.enabled  # closed on leaving the block
    assert "/svc/x" in {chunk.entity_path for chunk in rerun.chunk.RrdReader(path).stream()}
