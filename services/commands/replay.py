"""`mirrorfield replay FILE [--speed X] [--keys K...] [--trial-start WEIGHTS]`: a recording back onto the bus.

Republishes the messages of an MCAP file written by `mirrorfield record` (bus/bag.py) in sim-time order,
each payload exactly as recorded, on its key moved into this bus's cell (MF_CELL: a recording made in
cell0 replays into any cell). Which keys:
- `--keys K...` (key expressions, relative to the recorded cell or full): exactly those;
- default: every recorded key except those of services alive on the bus now (keys are named after their
  publisher, bus/keys.py): with tracking and cognition running, their recorded outputs (evidence, scene,
  decisions, frame acks) are not replayed, because the live services make them anew from the replayed
  inputs. That is how a demonstration is re-run offline with no twin: the camera's frames, the twin's
  state go out; tracking and cognition answer. (With the camera relay running but no twin, name the keys:
  `--keys 'camera/**' twin/state`, since the camera is alive yet has nothing to relay.)
Time: `--speed X` paces sim time at X times wall time (default 1); `--speed 0` goes as fast as the
consumers allow. Either way a stereo frame is held, as the unpaced twin holds it, until every consumer
that acknowledged frames in the recording (its `<service>/frame_ack` key) and is alive now has
acknowledged the frame `--max-lag` + 1 before it (a consumer silent for --ack-timeout s is no longer
waited for); so no frame overflows a consumer's queue and the replay gives the same evidence, the same
decisions, on a loaded machine or an idle one. At the end it waits for the last frame's acks too.
Requests are not in a recording (a queryable answers one caller, it cannot be overheard): `--trial-start
naive|links|keep` sends the TrialStart the trial protocol sends before a demonstration to tracking and
cognition first (fields at rest and the links chosen, as in the recorded trial). On a bus with access
control (MF_BUS_CERTS) only a key's publisher may publish it: replay with an identity allowed to publish
the replayed keys (MF_BUS_USER; by default it logs in as "trial").
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
import time
from pathlib import Path

import zenoh

from bus import codec, registry
from bus.bag import BagError, Record, read
from bus.config import BusConfig
from bus.errors import BadMessage, BusConfigError, BusError
from bus.inbox import Queue
from bus.keys import check_expr, parse
from bus.messages import FrameAck, TrialStart
from bus.session import Bus, open_bus
from services.commands.topic import tool_config


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("file", type=Path, metavar="FILE", help="an MCAP file written by `mirrorfield record`")
    parser.add_argument("--speed", type=float, default=1.0, help="sim time per wall time (default 1; 0: as fast "
                        "as the consumers allow)")
    parser.add_argument("--keys", nargs="+", metavar="K", help="replay only these key expressions")
    parser.add_argument("--trial-start", choices=("naive", "links", "keep"),
                        help="send TrialStart to tracking and cognition first, with these links")
    parser.add_argument("--max-lag", type=int, default=2, help="stereo frames a consumer may be behind (default 2)")
    parser.add_argument("--ack-timeout", type=float, default=10.0,
                        help="seconds a consumer may be silent before it is no longer waited for (default 10)")


def run(args: argparse.Namespace) -> int:
    try:
        if args.speed < 0:
            raise BusConfigError(f"--speed: {args.speed} is negative")
        config = tool_config(BusConfig.from_env())
        _, records = read(args.file)
        summary = asyncio.run(replay(config, records, args.speed, args.keys, args.trial_start, args.max_lag,
                                     args.ack_timeout))
    except BagError as exc:
        print(f"mirrorfield replay: {exc}", file=sys.stderr)
        return 1
    except BusError as exc:
        print(f"mirrorfield replay: {exc}", file=sys.stderr)
        return 1
    print(summary, file=sys.stderr)
    return 0


def move_to_cell(key: str, cell: str) -> str:
    _, service, topic = parse(key)
    return f"mf/{cell}/{service}/{topic}"


def publisher(key: str) -> str:
    """The service whose key this is (bus/keys.py names keys after their publisher)."""
    topic = registry.lookup(key)
    if topic is not None and topic.name != "frame_ack":
        return topic.owner
    return parse(key)[1]


def frame_index(record: Record) -> int | None:
    """The stereo index of a recorded Frame (None for any other message)."""
    if record.type != "Frame":
        return None
    try:
        data = codec.unpack(record.payload)
    except BadMessage:
        return None
    index = data.get("index") if isinstance(data, dict) else None
    return index if isinstance(index, int) else None


def select(records: list[Record], cell: str, keys: list[str] | None, alive: set[str]) -> tuple[list[Record], set[str]]:
    """(the records to replay, moved into `cell`; the services whose recorded keys were left out)."""
    moved = [Record(move_to_cell(r.key, cell), r.type, r.payload, r.sim_time, r.log_time_ns) for r in records]
    if keys:
        exprs = [zenoh.KeyExpr(check_expr(k if k.startswith("mf/") else f"mf/{cell}/{k.lstrip('/')}"))
                 for k in keys]
        return [r for r in moved if any(e.intersects(zenoh.KeyExpr(r.key)) for e in exprs)], set()
    skipped = {publisher(r.key) for r in moved} & alive
    return [r for r in moved if publisher(r.key) not in alive], skipped


class Acks:
    """The newest stereo index each consumer has acknowledged (FrameAck on <consumer>/frame_ack)."""

    def __init__(self, bus: Bus, consumers: set[str]) -> None:
        self.index: dict[str, int] = {}
        self.waiting = set(consumers)
        self.changed = asyncio.Event()
        self._inbox = bus.subscribe(bus.keys.frame_acks, FrameAck, Queue(100_000))
        self._task = asyncio.create_task(self._collect())

    async def _collect(self) -> None:
        async for ack in self._inbox:
            if ack.index > self.index.get(ack.consumer, -1):
                self.index[ack.consumer] = ack.index
                self.changed.set()

    async def wait(self, need: int, timeout: float) -> list[str]:
        """Until every consumer waited on has acked `need`; those silent for `timeout` s are dropped (returned)."""
        deadline = time.monotonic() + timeout
        while True:
            behind = {c for c in self.waiting if self.index.get(c, -1) < need}
            if not behind:
                return []
            left = deadline - time.monotonic()
            if left <= 0:
                self.waiting -= behind
                return sorted(behind)
            self.changed.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self.changed.wait(), left)

    async def close(self) -> None:
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task
        self._inbox.close()


async def replay(config: BusConfig, records: list[Record], speed: float = 1.0, keys: list[str] | None = None,
                 trial_start: str | None = None, max_lag: int = 2, ack_timeout: float = 10.0,
                 say=None) -> str:
    """Publish `records` (in the order given: bus.bag.read's sim-time order); returns a one-line summary."""
    say = say or (lambda text: print(f"mirrorfield replay: {text}", file=sys.stderr, flush=True))
    async with open_bus(config, service="replay", alive=False) as bus:
        alive = await bus.alive(1.0)
        chosen, skipped = select(records, config.cell, keys, alive)
        if skipped:
            say(f"not replaying the recorded keys of {', '.join(sorted(skipped))} (alive now: they publish anew)")
        ackers = {parse(r.key)[1] for r in records if r.key.endswith("/frame_ack")} & alive
        acks = Acks(bus, ackers)
        try:
            if trial_start:
                await _trial_start(bus, trial_start, alive)
            wall0, t0, last_index, dropped = time.monotonic(), None, None, []
            for r in chosen:
                index = frame_index(r)
                if index is not None and index != last_index and acks.waiting:
                    dropped += await acks.wait(index - max_lag - 1, ack_timeout)
                if speed > 0:
                    t0 = r.sim_time if t0 is None else t0
                    await asyncio.sleep(max(0.0, wall0 + (r.sim_time - t0) / speed - time.monotonic()))
                bus.put_raw(r.key, r.payload, block=True)
                last_index = index if index is not None else last_index
            if last_index is not None and acks.waiting:
                dropped += await acks.wait(last_index, ack_timeout)  # the consumers have seen the last frame
        finally:
            await acks.close()
        if dropped:
            say(f"no frame acks from {', '.join(sorted(set(dropped)))} for {ack_timeout:g} s: not waited for")
        span = (chosen[-1].sim_time - chosen[0].sim_time) if chosen else 0.0
        return (f"replayed {len(chosen)} messages on {len({r.key for r in chosen})} keys, {span:.2f} s of sim time "
                f"in {time.monotonic() - wall0:.2f} s" + (f", paced by the acks of {', '.join(sorted(ackers))}"
                                                         if ackers else ""))


async def _trial_start(bus: Bus, weights: str, alive: set[str]) -> None:
    start = TrialStart(trial=1, experiment="replay", weights=weights)
    for service, name in (("tracking", "tracking_trial"), ("cognition", "cognition_trial")):
        if service in alive:  # each service answers with its own reply type (bus.registry)
            await bus.request(getattr(bus.keys, name), start, registry.BY_NAME[name].reply, timeout=10.0)
