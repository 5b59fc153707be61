"""The demonstrator: a minimum-jerk act the bridge allows, a glove the cameras read, the object carried."""

import numpy as np
import pytest

from twin import demo_plan as P
from twin import scenario as S


def demo(**kw):
    return S.default().with_demonstration(**kw)


# ---------------------------------------------------------------- pure plan

def test_min_jerk_starts_and_ends_at_rest():
    assert P.min_jerk(0.0) == 0.0 and P.min_jerk(1.0) == 1.0 and P.min_jerk(0.5) == pytest.approx(0.5)
    h = 1e-4
    for tau in (0.0, 1.0):  # zero velocity and acceleration at both ends
        v = (P.min_jerk(tau + h) - P.min_jerk(tau - h)) / (2 * h)
        a = (P.min_jerk(tau + h) - 2 * P.min_jerk(tau) + P.min_jerk(tau - h)) / h**2
        assert abs(v) < 1e-3 and abs(a) < 1e-2


def test_the_glove_is_magenta_on_the_palm_side_and_cyan_on_the_back():
    palm = [b for b in P.GLOVE if b.name == "palm_palm"][0]
    back = [b for b in P.GLOVE if b.name == "palm_back"][0]
    assert palm.part == P.PALM and palm.center[2] > 0  # +z is the palm normal
    assert back.part == P.BACK and back.center[2] < 0


@pytest.mark.parametrize("grip, normal", [("PG", (0, 0, -1)), ("FG", (0, -1, 0))], ids=["PG-palm-down", "FG-palm-side"])
def test_at_the_grasp_the_palm_faces_the_object(grip, normal):
    sc = demo(grip=grip, transport="AT" if grip == "PG" else "BT", goal="high" if grip == "PG" else "low")
    plan = P.plan(sc)
    hand = plan.hand_pose(plan.grasp_time - 0.01)
    np.testing.assert_allclose(hand[:3, 2], normal, atol=1e-6)
    assert np.isclose(np.linalg.det(hand[:3, :3]), 1.0)
    to_object = P.layout.object_start(sc) - hand[:3, 3]
    assert to_object @ hand[:3, 2] > 0.01  # the object lies on the palm's side


def test_the_hand_path_is_continuous_and_starts_and_ends_at_rest():
    sc = demo(grip="PG", transport="AT", goal="high")
    plan = P.plan(sc)
    ts = np.arange(0.0, plan.duration, 0.002)
    pos = np.array([plan.hand_pose(t)[:3, 3] for t in ts])
    assert np.abs(np.diff(pos, axis=0)).max() < 0.002  # < 1 m/s everywhere, no jumps
    np.testing.assert_allclose(plan.hand_pose(0.0), plan.hand_pose(plan.duration), atol=0.03)
    assert pos[0][0] > max(t.position[0] for t in sc.targets.values())  # rests beyond the targets, far from the robot


@pytest.mark.parametrize("grip, transport, goal", [("PG", "AT", "high"), ("FG", "BT", "low")], ids=["PG-AT-high", "FG-BT-low"])
def test_with_the_bar_the_papers_two_acts_pass(grip, transport, goal):
    sc = demo(grip=grip, transport=transport, goal=goal, bar=True)
    P.check_clearance(sc, P.plan(sc))


@pytest.mark.parametrize("grip, transport, goal, hit", [
    ("PG", "BT", "low", "bar"),  # a top grasp stacked on the object does not fit under the bar
    ("FG", "AT", "high", "bar"),  # a side grasp onto the platform behind the deck hits it
    ("PG", "AT", "low", "bar"),  # the low target under the deck cannot be reached from above
], ids=["PG-BT-low", "FG-AT-high", "PG-AT-low"])
def test_with_the_bar_impossible_acts_are_refused_naming_what_they_hit(grip, transport, goal, hit):
    sc = demo(grip=grip, transport=transport, goal=goal, bar=True)
    with pytest.raises(P.ClearanceError, match=f"hits {hit}"):
        P.check_clearance(sc, P.plan(sc))


@pytest.mark.parametrize("grip, transport, goal", [("FG", "AT", "high"), ("PG", "BT", "low"), ("PG", "AT", "low")],
                         ids=["FG-AT-high", "PG-BT-low", "PG-AT-low"])
def test_without_the_bar_the_human_may_do_them(grip, transport, goal):
    sc = demo(grip=grip, transport=transport, goal=goal, bar=False)
    P.check_clearance(sc, P.plan(sc))


def test_at_flies_over_the_bar_and_bt_stays_under_it():
    over = P.plan(demo(grip="PG", transport="AT", goal="high"))
    under = P.plan(demo(grip="FG", transport="BT", goal="low"))
    sc = S.default()
    bar_top = sc.bridge.bar_height + sc.bridge.thickness
    x0, x1 = sc.bridge.position[0] - sc.bridge.depth / 2, sc.bridge.position[0] + sc.bridge.depth / 2

    def heights_over_deck(plan):
        return [plan.object_pose(t)[2, 3] for t in np.arange(0, plan.duration, 0.01)
                if plan.holding(t) and x0 <= plan.object_pose(t)[0, 3] <= x1]

    assert min(heights_over_deck(over)) - sc.object.size[2] / 2 > bar_top
    assert max(heights_over_deck(under)) + sc.object.size[2] / 2 < sc.bridge.bar_height


def test_the_same_seed_gives_the_same_plan_and_another_seed_a_slightly_different_one():
    a, b = P.plan(demo(grip="PG")), P.plan(demo(grip="PG"))
    assert a.duration == b.duration and all(np.array_equal(s.b, t.b) for s, t in zip(a.segments, b.segments))
    c = P.plan(S.Scenario(seed=7).with_demonstration(grip="PG"))
    assert c.duration != a.duration
    assert abs(c.duration - a.duration) < 0.15 * a.duration


# ---------------------------------------------------------------- in the scene

def glove_pixels(img):
    """Counts of (magenta, cyan) pixels: strong chroma of each glove colour."""
    i = img.astype(int)
    r, g, b = i[..., 0], i[..., 1], i[..., 2]
    return int(((r > g + 50) & (b > g + 50)).sum()), int(((g > r + 50) & (b > r + 50)).sum())


def staged(**kw):
    from twin.cameras import StereoCameras, StereoRig, occluder_pose
    from twin.demonstrator import Demonstrator
    from twin.world import World

    world = World(demo(**kw))
    rig = StereoRig(width=320, height=240)
    return world, StereoCameras(world.scene, rig), Demonstrator(world, occluder_pose(rig))


def play(world, demonstrator, until=None):
    plan = demonstrator.plan
    t, end = 0.0, plan.duration + 0.3 if until is None else until
    while t < end:
        demonstrator.update(t)
        world.step()
        t += world.dt
    return t


@pytest.mark.render
@pytest.mark.parametrize("grip, dominant", [("PG", "cyan"), ("FG", "magenta")], ids=["PG-back-up", "FG-palm-seen"])
def test_frames_show_the_glove_and_its_palm_orientation(grip, dominant):
    world, cams, d = staged(grip=grip, transport="AT" if grip == "PG" else "BT", goal="high" if grip == "PG" else "low")
    plan = d.start()
    d.update(plan.grasp_time - 0.01)
    for name, img in cams.capture().items():
        magenta, cyan = glove_pixels(img)
        assert magenta + cyan > 200, name
        if dominant == "cyan":
            assert cyan > 4 * magenta, name
        else:
            assert magenta > 2 * cyan, name


@pytest.mark.render
def test_the_occluder_hides_the_act_after_the_grasp_and_only_then():
    world, cams, d = staged(grip="PG", transport="AT", goal="high", occlusion="after-grasp")
    plan = d.start()
    seen = {}
    for label, t in (("reach", 0.5 * plan.grasp_time), ("after", plan.grasp_time + 0.01),
                     ("transport", plan.grasp_time + 1.0)):
        d.update(t)
        seen[label] = [sum(glove_pixels(img)) for img in cams.capture().values()]
    assert min(seen["reach"]) > 200
    assert seen["after"] == [0, 0] and seen["transport"] == [0, 0]
    world.reset()
    assert not world.occluder_shown


@pytest.mark.render
def test_without_occlusion_the_transport_stays_in_view():
    world, cams, d = staged(grip="PG", transport="AT", goal="high")
    plan = d.start()
    d.update(plan.grasp_time + 1.0)
    assert all(sum(glove_pixels(img)) > 200 for img in cams.capture().values())


@pytest.mark.parametrize("kw", [dict(grip="PG", transport="AT", goal="high"), dict(grip="FG", transport="BT", goal="low"),
                                dict(grip="FG", transport="AT", goal="high", bar=False)],
                         ids=["PG-AT-high", "FG-BT-low", "FG-AT-high-no-bar"])
def test_the_demonstration_carries_the_object_to_the_goal(kw):
    world, _, d = staged(**kw)
    d.start()
    assert world.bar_present == kw.get("bar", True)
    play(world, d)
    assert world.placed_at() == kw["goal"]
    world.reset()  # back to the robot's view: the bar as bridge.bar says, the object at its start
    assert world.bar_present and world.placed_at() is None


def test_an_impossible_demonstration_is_refused_before_anything_moves():
    from twin.demonstrator import DemonstrationError

    world, _, d = staged(grip="PG", transport="BT", goal="low", bar=True)
    before = world.object_position()
    with pytest.raises(DemonstrationError, match="bar"):
        d.start()
    np.testing.assert_array_equal(world.object_position(), before)


@pytest.mark.render
def test_the_same_seed_gives_the_same_frames_and_outcome():
    runs = []
    for _ in range(2):
        world, cams, d = staged(grip="FG", transport="BT", goal="low")
        plan = d.start()
        t = play(world, d, until=plan.grasp_time + 0.5)
        frames = cams.capture()
        runs.append((t, frames, world.object_position()))
    (t1, f1, p1), (t2, f2, p2) = runs
    assert t1 == t2
    np.testing.assert_array_equal(p1, p2)
    for name in f1:
        np.testing.assert_array_equal(f1[name], f2[name])


@pytest.mark.parametrize("kw", [dict(grip="PG", transport="AT", goal="high"), dict(grip="FG", transport="BT", goal="low")],
                         ids=["PG-AT-high", "FG-BT-low"])
def test_the_hand_stays_well_below_the_robot_waiting_at_home(kw):
    from twin.sim import TwinSim

    sim = TwinSim(demo(**kw))
    forward = [link.entity_pose.p for link in sim.robot.articulation.get_links() if link.entity_pose.p[0] > 0.2]
    robot_low = min(p[2] for p in forward)  # the robot's hand, reaching over the table at HOME
    plan = P.plan(sim.scenario)
    glove_high = max(P.glove_aabbs(plan.hand_pose(t))[:, 1, 2].max() for t in np.arange(0.0, plan.duration, 0.02))
    assert robot_low - glove_high > 0.15
