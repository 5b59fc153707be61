"""A stand-in cell for campaign tests: a trial service (trial/run) on a real bus whose answers depend only
on the request (the world's scenario and the experiment), after MF_FAKE_DELAY s: the goal-directed robot
succeeds, the via-point imitator succeeds or collides by a hash of the request. `python -m tests.e2e.fake_cell`."""

from __future__ import annotations

import asyncio
import os
import sys
import zlib

from bus.messages import ExperimentReport, RunExperiment
from bus.session import open_bus
from services.protocol.experiments import preset
from twin import scenario as scn


def facts_for(req: RunExperiment) -> list[dict]:
    out = []
    for k, sc in enumerate(preset(req.experiment, scn.loads(req.scenario))):
        d = sc.demonstration
        h = zlib.crc32(f"{req.scenario}|{req.experiment}|{k}".encode())
        ok = True  # the robot succeeds (a failure would make the campaign ask the planner's oracle: seconds)
        f = {"experiment": req.experiment,
             "demonstration": {"grip": d.grip, "transport": d.transport, "goal": d.goal, "bar": d.bar,
                               "occlusion": d.occlusion},
             "observed": {"grip": d.grip, "transport": None, "goal": None},
             "decision": {"goal": d.goal, "grip": "PG" if d.goal == "high" else "FG",
                          "transport": "AT" if d.goal == "high" else "BT", "t_decision": 0.5},
             "plan": {"ok": True, "reason": "ok"},
             "outcome": {"placed_at": d.goal if ok else None, "collisions": 0, "contacts": [], "upright": True},
             "success": ok, "scene_error_cm": {"object": (h % 100) / 100, "max": (h % 100) / 100, "missing": []},
             "wall_s": 0.1}
        if req.viapoint and k == len(preset(req.experiment, sc)) - 1:
            f["viapoint"] = {"success": h % 2 == 0, "class": None if h % 2 == 0 else "physics",
                             "why": "" if h % 2 == 0 else "collided: palm/bar"}
        out.append(f)
    return out


async def main() -> None:
    delay = float(os.environ.get("MF_FAKE_DELAY", "0.5"))
    async with open_bus(service="trial") as bus:
        async def handle(req: RunExperiment) -> ExperimentReport:
            await asyncio.sleep(delay)
            facts = facts_for(req)
            return ExperimentReport(report={"experiment": req.experiment}, facts=facts)

        bus.serve(bus.keys.trial_run, RunExperiment, handle)
        await asyncio.Event().wait()


if __name__ == "__main__":
    from bus.process import run

    sys.exit(run(main))
