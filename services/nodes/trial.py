"""The trial service: serves trial/run (RunExperiment -> ExperimentReport) with the protocol of
services/protocol/trial.py and the experiments of services/protocol/experiments.py; with `viapoint` the
via-point imitator follows the experiment's last observation too. The reply's `facts` (one per trial,
services/protocol/campaign.trial_facts) are what `mirrorfield campaign` classifies; each cell runs one
trial service, so a campaign spreads its worlds over every cell alive on the bus."""

from __future__ import annotations

import asyncio
import sys

from bus.messages import ExperimentReport, RunExperiment
from bus.session import open_bus
from services.protocol import campaign, experiments, sequence, viapoint
from services.protocol.trial import Trial
from services.telemetry.sink import Telemetry


async def handle(trial: Trial, req: RunExperiment) -> ExperimentReport:
    scenario = experiments.scenario_from(req.scenario, req.seed)
    records = await experiments.run_experiment(trial, req.experiment, scenario)
    last, vp, rows = records[-1], None, None
    if req.viapoint and isinstance(last, sequence.SequenceRecord):  # issue 16: act by act, in the report
        rows = await sequence.imitated(trial, last)
    elif req.viapoint:
        vp = await viapoint.imitate(trial, last)
    facts = [campaign.trial_facts(r, vp if r is last else None) for r in records]
    report = last.report() | ({} if rows is None else {"viapoint": rows})
    return ExperimentReport(t=trial.sim_t, report=report, trials=[r.report() for r in records], facts=facts)


async def main() -> None:
    """Serve trial/run: RunExperiment -> ExperimentReport, one experiment at a time."""
    with Telemetry.from_env("trial") as tele:
        async with open_bus(service="trial") as bus:
            trial = Trial(bus, tele)
            lock = asyncio.Lock()  # the cell's twin and cognition run one trial at a time

            async def serve(req: RunExperiment) -> ExperimentReport:
                async with lock:
                    return await handle(trial, req)

            bus.serve(bus.keys.trial_run, RunExperiment, serve)
            await asyncio.Event().wait()


if __name__ == "__main__":
    from bus.process import run

    sys.exit(run(main))
