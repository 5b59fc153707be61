"""The golden whole acts (issue 15): plans of the planner before its act was made faster, recorded once.

`python -m tests.planner.act_golden` rewrites tests/planner/data/act_golden.npz from the current
planner (do that only when a change is *meant* to change plans, and say so in the commit). The cases
are services.bench.planner.act_cases: the default scene and campaign worlds, perceived margins, the
paper's two successful acts and one that must fail, planned from HOME the way the planner service
plans them (planner.act.plan_act on a Workspace).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

PATH = Path(__file__).parent / "data" / "act_golden.npz"
WORLDS = 2  # campaign worlds next to the default scene


def record(model, net) -> dict[str, np.ndarray]:
    from planner.act import plan_act
    from planner.robot import HOME
    from services.bench.planner import act_cases

    out: dict[str, np.ndarray] = {}
    for name, ws, grip, prim, goal in act_cases(WORLDS, failing=True):
        r = plan_act(model, net, ws, HOME, grip, prim, goal)
        out[f"{name}/ok"] = np.array(r.ok)
        out[f"{name}/reason"] = np.array(r.reason)
        if r.ok:
            out[f"{name}/q"] = r.trajectory.q
            out[f"{name}/times"] = r.trajectory.times
            out[f"{name}/segments"] = np.array([(s.first, s.last) for s in r.trajectory.segments])
    return out


if __name__ == "__main__":
    from planner import network, robot

    m = robot.load_or_default()
    data = record(m, network.build(m))
    PATH.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(PATH, **data)
    print(f"wrote {PATH}: {sorted(k for k in data if k.endswith('/ok'))}", file=sys.stderr)
