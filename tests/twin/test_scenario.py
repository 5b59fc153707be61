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
