"""`mirrorfield trial` and the trial service's campaign request on the in-memory bus (stand-in services)."""

import pytest

from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import RunExperiment, Stage
from services.nodes import trial as trial_node
from services.protocol.experiments import run_demonstration
from services.protocol.trial import Trial
from tests.e2e.test_trial_fake_bus import FAST, Stack
from twin import scenario as scn


class Recording(Stack):
    """The stand-in stack, also keeping the scenario each Stage asked the twin to build."""

    def __init__(self, bus, links=True):
        self.staged = []
        super().__init__(bus, links)

    def ack(self, name):
        plain = super().ack(name)
        if name != "stage":
            return plain

        async def stage(req: Stage):
            self.staged.append(scn.loads(req.scenario))
            return await plain(req)
        return stage


MINE = scn.default().with_demonstration(grip="FG", transport="BT", goal="low", occlusion="after-grasp")


@pytest.mark.asyncio
@pytest.mark.parametrize("links, weights", [("naive", "naive"), ("trained", "links"), ("keep", "keep")])
async def test_the_scenarios_own_demonstration_plays_as_written(links, weights):
    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Recording(sb)
        rec = await run_demonstration(Trial(tb, timeouts=FAST), MINE, links)
    assert stack.staged == [MINE] and f"cognition:{weights}" in stack.calls
    assert rec.experiment == "trial" and rec.report()["outcome"]["success"]


@pytest.mark.asyncio
async def test_a_demonstration_the_demonstrator_cannot_play_is_refused_before_anything_moves():
    raised = scn.loads("[bridge]\nbar_height = 0.20\n")
    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Recording(sb)
        with pytest.raises(scn.ScenarioError, match="demonstrator cannot play"):
            await run_demonstration(Trial(tb, timeouts=FAST), raised, "naive")
    assert stack.calls == []


@pytest.mark.asyncio
async def test_unknown_links_are_refused_naming_the_choices():
    net = FakeNetwork()
    async with open_fake_bus(net, service="trial") as tb:
        with pytest.raises(ValueError, match="naive, trained, keep"):
            await run_demonstration(Trial(tb, timeouts=FAST), MINE, "learned")


@pytest.mark.asyncio
async def test_the_trial_service_returns_the_facts_and_the_imitators_copy_of_each_experiment():
    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Recording(sb)
        rep = await trial_node.handle(Trial(tb, timeouts=FAST), RunExperiment(
            experiment="infer-goal-pg", scenario=scn.dumps(scn.default()), viapoint=True))
    assert stack.staged[0].demonstration == scn.DemonstrationSpec("PG", "AT", "high", True, "after-grasp")
    (facts,) = rep.facts
    assert facts["experiment"] == "infer-goal-pg" and facts["demonstration"]["occlusion"] == "after-grasp"
    # the stand-in's evidence has no hand track: the imitator has nothing to follow and does not move
    assert facts["viapoint"]["class"] == "perception" and "nothing to follow" in facts["viapoint"]["why"]
    assert stack.calls.count("execute") == 1  # the goal-directed robot's execution only


def test_the_trial_command_refuses_an_unplayable_scenario_with_one_line(tmp_path, capsys):
    from services.cli import main

    f = tmp_path / "raised.toml"
    f.write_text("[bridge]\nbar_height = 0.20\n")
    assert main(["trial", "--scenario", str(f)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "demonstrator cannot play" in err and str(f) in err
