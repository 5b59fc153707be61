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
message in order; overflow dropped, counted and logged); the default is Queue(1000).

Modules: config, keys, codec, validate, messages, inbox, session, server, health, process, fake, errors.
Exceptions (bus.errors): BusError > BusConfigError, BadMessage, BusTimeout, RemoteError, BusClosed.
"""
