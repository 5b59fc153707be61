"""mirrorfield's bus: typed msgpack messages over Eclipse Zenoh with an asyncio API (ARCHITECTURE.md section 3).

    from bus.config import BusConfig          BusConfig.from_env() reads MF_CELL, MF_ZENOH_* once
    from bus.session import open_bus, Latest, Queue
    from bus.messages import Frame, encode, decode, ...
    async with open_bus(service="tracking") as bus:          # health token declared
        frames = bus.subscribe(bus.keys.camera_frames, Frame, Latest())
        await bus.publish(bus.keys.tracking_evidence, evidence)
        bus.serve(bus.keys.tracking_calibration, CalibrateRequest, handler)
        reply = await bus.request(bus.keys.planner_plan, request, PlanReply, timeout=5.0)
        alive = await bus.alive()
    bus.fake.open_fake_bus(...) gives the same API in memory, for tests of service logic.
    A service module ends with `sys.exit(bus.process.run(main))` (SIGTERM/SIGINT -> clean shutdown).

Subscriptions choose Latest() (newest per key, stale ones skipped and counted) or Queue(maxsize) (every
message in order; beyond its bounds the oldest dropped, counted per key and logged); the default is
Queue(1000). Both are bounded in bytes too (16 MiB), and so is the hand-off from zenoh's thread.

Nothing a peer sends can end a service: decoding raises only BadMessage (counted, rate-limited log);
every request is answered, with its reply or an ErrorReply whose `kind` is a bus.errors.ErrorKind
(bad-request, internal, busy, cancelled, ...); at most `concurrency` handlers run and `backlog` wait per
queryable (more are answered busy); a handler whose caller's timeout has passed is cancelled.

Modules: config, keys, registry (which type each key carries), codec, validate, semantic (what fields
mean), messages, inbox, ratelog, session, server, health, process, fake, malloc, errors;
credentials (a `mirrorfield certs` directory as zenoh settings), access (the routers' access-control policy).
Exceptions (bus.errors): BusError > BusConfigError, BadMessage, BusTimeout, RemoteError, RequestRefused,
BusClosed.
"""
