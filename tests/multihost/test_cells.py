"""Two complete robot cells on one bus: their own twin, camera, tracking, cognition, planner and links file,
different MF_CELL, one router; cell red trains while cell green copies the means, at the same time.

No crosstalk is shown three ways: every message on the bus is under its cell's keys and carries its own
cell's scene (tracking of red sees only the red object, of green only the green one); each cell's trial
events name only its own experiment; and afterwards red's cognition holds the links it trained while
green's has none (it refuses `links`). Both experiments succeed. Loopback only (no root needed).
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

from bus import codec
from bus.config import BusConfig
from bus.errors import RemoteError
from bus.inbox import Queue
from bus.messages import TrialStart, TrialStarted
from bus.session import open_bus
from tests.deploy.launcher_helpers import free_port

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.render, pytest.mark.timeout(900)]
CELLS = {"red": ("train", "red", ("low", "FG", "BT")), "green": ("copy-means", "green", ("high", "PG", "AT"))}
SERVICES = "twin,camera,tracking,cognition,planner"  # with `--profile cell`: not the shared router, no hub


def mf(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


def cell_env(tmp: Path, port: int, cell: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MF_")}
    env.update(MF_ROUTER_PORT=str(port), MF_CELL=cell, MF_RERUN="off", MF_STATE_DIR=str(tmp / cell / "launcher"),
               MF_RUN_ID=f"cells-{cell}", MF_TWIN_PACED="0", MF_TWIN_ACK_FROM="tracking", MF_TWIN_SIZE="640x480",
               MF_TWIN_EXEC_FPS="2", MF_COGNITION_WEIGHTS=str(tmp / cell / "links.npz"))
    return env


async def _probe(port: int, seen: dict, stop: asyncio.Event) -> None:
    """Everything on the bus, every cell: (key -> decoded payloads) while the experiments run."""
    config = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    async with open_bus(config, service="probe", alive=False) as bus:
        sub = bus.subscribe("mf/**", None, Queue(1_000_000))

        async def collect() -> None:
            async for key, (payload, _source) in sub.items():
                if "/frame/" not in key:  # images: the keys are enough
                    seen[key].append(codec.unpack(payload))
                else:
                    seen[key].append(None)

        task = asyncio.create_task(collect())
        await stop.wait()
        task.cancel()


@pytest.fixture(scope="module")
def cells(tmp_path_factory):
    tmp = Path(tmp_path_factory.mktemp("cells"))
    port = free_port()
    router_env = {**cell_env(tmp, port, "red"), "MF_STATE_DIR": str(tmp / "router" / "launcher")}
    envs = {cell: cell_env(tmp, port, cell) for cell in CELLS}
    ups = []
    try:
        ups.append(("router", router_env, subprocess.run(
            mf("up", "-d", "--only", "router", "--run-dir", str(tmp / "router" / "run")), env=router_env, cwd=REPO,
            capture_output=True, text=True, timeout=120)))
        assert ups[0][2].returncode == 0, ups[0][2].stderr
        procs = {cell: subprocess.Popen(mf("up", "-d", "--profile", "cell", "--only", SERVICES,
                                           "--run-dir", str(tmp / cell / "run"), "--wait-timeout", "300"),
                                        env=env, cwd=REPO, text=True,
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
                 for cell, env in envs.items()}
        for cell, proc in procs.items():
            out, _ = proc.communicate(timeout=400)
            ups.append((cell, envs[cell], proc))
            assert proc.returncode == 0, f"cell {cell} did not come up:\n{out[-2000:]}"

        async def run_both():
            seen: dict[str, list] = defaultdict(list)
            stop = asyncio.Event()
            probe = asyncio.create_task(_probe(port, seen, stop))
            await asyncio.sleep(1.0)  # the probe's subscription is declared before the first stage
            runs = {}
            for cell, (experiment, color, _) in CELLS.items():
                scenario = tmp / f"{cell}.toml"
                scenario.write_text(f'[object]\ncolor = "{color}"\n')
                runs[cell] = await asyncio.create_subprocess_exec(
                    *mf("experiment", experiment, "--scenario", str(scenario), "--json", "--timeout", "120"),
                    env=envs[cell], cwd=REPO, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
            results = {cell: await proc.communicate() for cell, proc in runs.items()}
            stop.set()
            await probe
            links = {}
            async with open_bus(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)), service="probe",
                                alive=False) as bus:
                for cell in CELLS:
                    key = f"mf/{cell}/cognition/trial"
                    try:
                        await bus.request(key, TrialStart(trial=99, experiment="check", weights="links"), TrialStarted,
                                          timeout=10.0)
                        links[cell] = "loaded"
                    except RemoteError as exc:
                        links[cell] = exc.message
            return {cell: (runs[cell].returncode, out.decode(), err.decode())
                    for cell, (out, err) in results.items()}, seen, links

        results, seen, links = asyncio.run(run_both())
        yield {"results": results, "seen": seen, "links": links, "tmp": tmp}
    finally:
        for _name, env, _ in reversed(ups):
            subprocess.run(mf("down"), env=env, cwd=REPO, capture_output=True, timeout=120)


@pytest.mark.parametrize("cell", list(CELLS))
def test_both_cells_succeed_at_the_same_time(cells, cell):
    code, out, err = cells["results"][cell]
    assert code == 0, err[-1500:]
    report = json.loads(out.strip().splitlines()[-1])
    goal, grip, transport = CELLS[cell][2]
    d = report["decision"]
    assert (d["goal"], d["grip"], d["transport"]) == (goal, grip, transport)
    assert report["outcome"] == {"placed_at": goal, "collisions": 0, "success": True}


def test_every_message_stays_in_its_cell(cells):
    seen = cells["seen"]
    assert {key.split("/")[1] for key in seen} == set(CELLS), sorted(seen)[:20]
    for cell, (experiment, color, _) in CELLS.items():
        colours = {e["color"] for e in seen[f"mf/{cell}/tracking/evidence"] if e["color"]}
        assert colours == {color}, f"tracking of {cell} saw {colours}"
        experiments = {e["experiment"] for e in seen[f"mf/{cell}/trial/events"]}
        assert experiments == {experiment}, f"trial events of {cell}: {experiments}"


def test_each_cell_has_its_own_links(cells):
    assert cells["links"]["red"] == "loaded"
    assert "no links persisted" in cells["links"]["green"]
    assert (cells["tmp"] / "red" / "links.npz").exists() and not (cells["tmp"] / "green" / "links.npz").exists()
