"""The trial service: serves trial/run (RunExperiment -> ExperimentReport) with the protocol of
services/protocol/trial.py and the experiments of services/protocol/experiments.py."""

from __future__ import annotations

import asyncio
import sys

from bus.messages import ExperimentReport, RunExperiment
from bus.session import open_bus
from services.protocol import experiments
from services.protocol.trial import Trial
from services.telemetry.sink import Telemetry


async def main() -> None:
    """Serve trial/run: RunExperiment -> ExperimentReport."""
    with Telemetry.from_env("trial") as tele:
        async with open_bus(service="trial") as bus:
            trial = Trial(bus, tele)

            async def handle(req: RunExperiment) -> ExperimentReport:
                scenario = experiments.scenario_from(req.scenario, req.seed)
                records = await experiments.run_experiment(trial, req.experiment, scenario)
                return ExperimentReport(t=trial.sim_t, report=records[-1].report(),
                                        trials=[r.report() for r in records])

            bus.serve(bus.keys.trial_run, RunExperiment, handle)
            await asyncio.Event().wait()


if __name__ == "__main__":
    from bus.process import run

    sys.exit(run(main))
