"""Scenario files: the embedded default builds, round-trips through TOML, and broken files name the key."""

import subprocess
import sys

import numpy as np
import pytest

from twin import layout
from twin import scenario as scn


def test_default_round_trips_through_toml():
    s = scn.default()
    assert scn.loads(scn.dumps(s)) == s


def test_missing_keys_take_defaults_and_given_keys_win():
    s = scn.loads('seed = 7\n[bridge]\nbar_height = 0.18\n[demonstration]\ngrip = "FG"\n')
    assert s.seed == 7 and s.bridge.bar_height == 0.18 and s.demonstration.grip == "FG"
    assert s.object == scn.default().object


def test_with_demonstration_keeps_the_world():
    s = scn.default()
    t = s.with_demonstration(grip="FG", transport="BT", goal="low", occlusion="after-grasp")
    assert t.object == s.object and t.bridge == s.bridge and t.targets == s.targets and t.seed == s.seed
    assert t.demonstration.occlusion == "after-grasp"


@pytest.mark.parametrize(
    "text, key",
    [
        ("colour = 1\n", "colour"),
        ('[object]\ncolor = "mauve"\n', "object.color"),
        ("[object]\nposition = [0.3]\n", "object.position"),
        ("[object]\nposition = [1.6, 0.0]\n", "object.position"),
        ("[object]\nposition = [0.05, 0.0]\n", "object.position"),
        ('[bridge]\nbar_height = "high"\n', "bridge.bar_height"),
        ("[bridge]\nbar_height = 0.05\n", "bridge.bar_height"),
        ("[bridge]\nwidth = 0.3\n", "bridge.width"),
        ("[targets]\nmiddle = {position = [0.6, 0.0], height = 0.1}\n", "targets.middle"),
        ("[targets]\nhigh = {position = [1.3, 0.0], height = 0.1}\n", "targets.high.position"),
        ("[targets]\nhigh = {position = [0.7, 0.0], height = 0.0}\n", "targets.high.height"),
        ('[demonstration]\ngrip = "power"\n', "demonstration.grip"),
        ('[demonstration]\nocclusion = "always"\n', "demonstration.occlusion"),
        ("seed = -1\n", "seed"),
        ("seed = \n", "TOML"),
    ],
    ids=lambda v: v if isinstance(v, str) and "\n" not in v else None,
)
def test_broken_scenario_is_refused_naming_the_key(text, key):
    with pytest.raises(scn.ScenarioError, match=key.replace(".", r"\.")):
        scn.loads(text)


def test_layout_puts_low_target_under_the_bar_and_high_behind_it():
    s = scn.default()
    bar = next(b for b in layout.bridge(s) if b.kind == "bar")
    low, high = layout.place_position(s, "low"), layout.place_position(s, "high")
    assert bar.lower[0] <= low[0] <= bar.upper[0]  # under the deck
    assert high[0] > bar.upper[0]  # directly behind it
    assert high[2] > low[2]
    assert not any(b.kind == "bar" for b in layout.bridge(s, bar=False))


def test_object_rests_on_its_target_surface():
    s = scn.default()
    for goal in scn.GOALS:
        box = layout.object_box(s, at=goal)
        assert box.lower[2] == pytest.approx(layout.surface_height(s, goal))
        np.testing.assert_allclose(box.center, layout.place_position(s, goal))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "services.cli", "scenario", *args], capture_output=True, text=True)


def test_cli_show_prints_the_default_and_check_names_the_bad_key(tmp_path):
    shown = run_cli("show")
    assert shown.returncode == 0 and scn.loads(shown.stdout) == scn.default()
    good = tmp_path / "good.toml"
    good.write_text(shown.stdout)
    assert run_cli("check", str(good)).returncode == 0
    bad = tmp_path / "bad.toml"
    bad.write_text('[demonstration]\ntransport = "sideways"\n')
    checked = run_cli("check", str(bad))
    assert checked.returncode == 1 and "demonstration.transport" in checked.stderr


def test_check_refuses_a_demonstration_the_demonstrator_cannot_play_naming_why():
    raised = scn.loads("[bridge]\nbar_height = 0.20\n")  # validates: the object and the FG hand still fit
    with pytest.raises(scn.ScenarioError, match=r"demonstration: .*PG\+AT to high: the hand hits bar"):
        scn.check(raised)
    assert scn.check(raised.with_demonstration(grip="FG", transport="BT", goal="low")) is not None
    assert scn.check(scn.default()) == scn.default()


def test_check_and_the_twin_use_the_demonstrators_own_feasibility_test(monkeypatch):
    from types import SimpleNamespace

    from twin import demo_plan
    from twin.demonstrator import DemonstrationError
    from twin.sim import TwinSim

    def refuse(s):
        raise demo_plan.ClearanceError("refused by playable")

    monkeypatch.setattr(demo_plan, "playable", refuse)
    with pytest.raises(scn.ScenarioError, match="refused by playable"):
        scn.check(scn.default())
    with pytest.raises(DemonstrationError, match="refused by playable"):
        TwinSim.check_demonstration(SimpleNamespace(scenario=scn.default()))


def test_scenario_check_command_fails_on_an_unplayable_demonstration(tmp_path):
    f = tmp_path / "raised.toml"
    f.write_text("[bridge]\nbar_height = 0.20\n")
    proc = subprocess.run([sys.executable, "-m", "services.cli", "scenario", "check", str(f)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "demonstrator cannot play it" in proc.stderr and "bar" in proc.stderr


def test_render_knobs_round_trip_and_out_of_range_ones_are_refused():
    s = scn.loads("[render]\nbrightness = 0.8\nnoise = 4.0\n")
    assert s.render == scn.RenderSpec(0.8, 4.0) and scn.loads(scn.dumps(s)) == s
    assert "[render]" not in scn.dumps(scn.default())  # the default file is unchanged
    for text, key in (("[render]\nbrightness = 0.1\n", "render.brightness"), ("[render]\nnoise = -1\n", "render.noise"),
                      ("[render]\ngamma = 2\n", "render.gamma")):
        with pytest.raises(scn.ScenarioError, match=key.replace(".", r"\.")):
            scn.loads(text)


def test_image_noise_is_zero_mean_of_the_asked_sigma_and_the_same_for_the_same_frame():
    from twin.sim import add_noise

    img = {"left": np.full((60, 80, 3), 128, np.uint8), "right": np.full((60, 80, 3), 128, np.uint8)}
    assert add_noise(img, 0.0, 1, 0) is img
    a, b, c = add_noise(img, 5.0, 1, 3), add_noise(img, 5.0, 1, 3), add_noise(img, 5.0, 1, 4)
    assert all(np.array_equal(a[k], b[k]) for k in img) and not np.array_equal(a["left"], c["left"])
    d = a["left"].astype(float) - 128
    assert abs(d.mean()) < 0.2 and 4.5 < d.std() < 5.5
