# The mirrorfield stack: one service per process. This one file is read by both
#   mirrorfield up [-d] [--only router,rerun]       local processes (deploy/launcher/stack.py; `down`, `status`)
#   docker compose -f deploy/compose.yaml --profile stack up      containers of deploy/Dockerfile
#     (build the one image first: docker build -f deploy/Dockerfile -t mirrorfield:latest .)
#
# Convention for adding a service (copy an entry below):
#   - the key is the service name; it is also the name of its health token mf/<cell>/health/<name>
#     (open_bus(service="<name>")), of its identity where the bus has credentials (MF_BUS_CERTS), and of
#     its module: `command: [mirrorfield, serve, <name>]` runs services/nodes/<name>.py's `async def main()`.
#   - `<<: *mf-service` (the one image, host network, volumes) and `environment: {<<: *bus-env, ...}` (client
#     of this host's router, telemetry hub); add your own MF_* settings.
#   - `healthcheck: *alive-check` plus `test: [CMD, python, -m, deploy.probe, alive, <name>]`: healthy
#     while its token is alive. Processes without a bus presence probe a port (`deploy.probe tcp H:P`).
#   - `depends_on` with `condition: service_healthy` for what must be up first; `required: false` on router
#     and rerun: they come along only while their profile is active, so a host whose hub runs elsewhere
#     starts `--profile router --only cognition,planner` (its router, not the hub).
#   - `restart`: "no" | on-failure[:N] | always (quote "no": YAML reads a bare no as false).
#   - `profiles`: [stack] once services/nodes/<name>.py exists (started by default: x-mirrorfield.default_profiles);
#     [planned] while it does not (never started unless named: `mirrorfield up --only <name>`).
#     router is also in profile `router`, rerun in `hub`: `--profile router` alone starts just this host's router.
#
# Variables (${VAR:-default}; `mirrorfield up` sets MF_RUN_DIR and MF_RUN_ID for each run; with docker pass
# MF_RUN_ID yourself, e.g. MF_RUN_ID=run-$(date -u +%Y%m%d-%H%M%S), or every run shares one recording id):
#   MF_CELL (cell0), MF_RUN_DIR (logs and run.rrd), MF_RUN_ID (the Rerun recording id of every process);
#   where this host's router listens and clients connect (README "Running on several machines"):
#     MF_ROUTER_BIND (127.0.0.1) listen address, MF_ROUTER_HOST (127.0.0.1) where clients connect,
#     MF_ROUTER_PORT (7447), MF_ROUTER_PEERS (other hosts' routers, comma-separated endpoints: a mesh),
#     MF_ROUTER_NAME (router: its identity), MF_BUS_PROTO (tcp | tls), MF_BUS_CERTS (`mirrorfield certs` DIR),
#     MF_BUS_INSECURE (1 allows tcp beyond loopback);
#   the telemetry hub: MF_RERUN_BIND (127.0.0.1) where it listens, MF_RERUN_HOST (127.0.0.1) where services
#     send, MF_RERUN_PORT (9876), MF_RERUN (hub | file | off),
#     MF_RERUN_MEMORY_LIMIT (512MB: what the hub buffers for late viewers), MF_RERUN_SAVER_LIMIT (auto: the
#     saver's RSS before it rolls to the recording's next segment, run.1.rrd, ...; at least 80 MiB + the former);
#   the launcher rotates each service's log at MF_LOG_MAX_BYTES (20 MiB), keeping MF_LOG_BACKUPS (3) older files.
# Relative paths are relative to this directory, which is also the working directory in the image.

name: mirrorfield

x-bus-env: &bus-env
  MF_CELL: ${MF_CELL:-cell0}
  MF_ZENOH_MODE: ${MF_ZENOH_MODE:-client}
  MF_ZENOH_CONNECT: ${MF_BUS_PROTO:-tcp}/${MF_ROUTER_HOST:-127.0.0.1}:${MF_ROUTER_PORT:-7447}
  MF_ZENOH_CONFIG: zenoh/client.json5
  MF_BUS_CERTS: ${MF_BUS_CERTS:-}
  MF_BUS_USER: ""             # each service logs in as itself (its name), whatever the shell of `up` exports
  MF_RERUN: ${MF_RERUN:-}
  MF_RERUN_URL: rerun+http://${MF_RERUN_HOST:-127.0.0.1}:${MF_RERUN_PORT:-9876}/proxy
  MF_RUN_ID: ${MF_RUN_ID:-mirrorfield}
  MF_SCENARIO:                # no value: passed through from the environment of `up` (compose semantics)
  MF_LOG_LEVEL:

x-mf-service: &mf-service
  image: mirrorfield:latest   # one image for every service, built once (deploy/Dockerfile), never pulled
  pull_policy: never
  user: "${MF_DOCKER_USER:-10001}"   # not root (deploy/Dockerfile); the owner of the mounted var/ directories
  network_mode: host          # loopback addresses mean the same in a container as on the host
  volumes:                    # what outlives `down`: recordings, learned links, posture network, calibration
    - ../var/runs:/app/var/runs
    - ../var/cognition:/app/var/cognition
    - ../var/planner:/app/var/planner
    - ../var/calibration:/app/var/calibration
    - ../var/certs:/app/var/certs:ro
  stop_grace_period: 10s

x-alive-check: &alive-check
  interval: 10s               # the launcher re-checks at once when a token appears or vanishes
  timeout: 5s
  retries: 3
  start_period: 120s          # the twin compiles shaders and builds its scene before declaring alive
  # no start_interval: docker needs Engine >= 25 for it; the launcher checks every 0.2 s until healthy anyway

x-mirrorfield:
  bus: {<<: *bus-env, MF_BUS_USER: observer}  # the launcher watches liveliness through the same router
  default_profiles: [stack]
  restart_backoff: {initial: 0.5s, max: 30s, reset_after: 10s}

services:
  router:
    <<: *mf-service
    profiles: [stack, router]
    command: [mirrorfield, serve, router]
    environment:
      MF_CELL: ${MF_CELL:-cell0}
      MF_ZENOH_MODE: router
      MF_ZENOH_LISTEN: ${MF_BUS_PROTO:-tcp}/${MF_ROUTER_BIND:-127.0.0.1}:${MF_ROUTER_PORT:-7447}
      MF_ZENOH_CONNECT: ${MF_ROUTER_PEERS:-}     # the routers of the other hosts: a mesh, one router per host
      MF_ZENOH_CONFIG: zenoh/router.json5
      MF_BUS_CERTS: ${MF_BUS_CERTS:-}
      MF_BUS_USER: ${MF_ROUTER_NAME:-router}
      MF_BUS_INSECURE: ${MF_BUS_INSECURE:-}
    healthcheck:
      test: [CMD, python, -m, deploy.probe, tcp, "${MF_ROUTER_BIND:-127.0.0.1}:${MF_ROUTER_PORT:-7447}"]
      interval: 5s
      timeout: 2s
      retries: 3
    restart: always
    stop_grace_period: 5s

  rerun:
    <<: *mf-service
    profiles: [stack, hub]
    # services/telemetry/hub.py: the rerun gRPC proxy (--server-memory-limit bounds what it buffers for
    # late-joining viewers; it drops the oldest beyond it) and a saver writing everything to the recording,
    # rolled to run.1.rrd, run.2.rrd, ... past MF_RERUN_SAVER_LIMIT (rerun's --save holds memory in proportion
    # to what it has written), so the hub stays within the two limits + services.telemetry.hub.HUB_OVERHEAD_MIB.
    # MF_RERUN_BIND: the address other hosts send their telemetry to (the hub has no authentication: bind
    # it to an address only the deployment's hosts reach).
    command: [python, -m, services.telemetry.hub, --bind, "${MF_RERUN_BIND:-127.0.0.1}", --port, "${MF_RERUN_PORT:-9876}",
              --server-memory-limit, "${MF_RERUN_MEMORY_LIMIT:-512MB}", --saver-rss-limit, "${MF_RERUN_SAVER_LIMIT:-auto}",
              --save, "${MF_RUN_DIR:-/app/var/runs}/run.rrd"]
    healthcheck:
      test: [CMD, python, -m, deploy.probe, tcp, "${MF_RERUN_BIND:-127.0.0.1}:${MF_RERUN_PORT:-9876}"]
      interval: 5s
      timeout: 2s
      retries: 3
    restart: on-failure
    stop_grace_period: 15s   # the saver catches up before it stops (services/telemetry/hub.py DRAIN_S)

  twin:
    <<: *mf-service
    profiles: [stack]
    command: [mirrorfield, serve, twin]
    environment:
      <<: *bus-env
      MF_TWIN_SIZE: ${MF_TWIN_SIZE:-640x480}   # vision needs >= 480 px width to see the markers
      # rgb8: raw pixels through shared memory, for a host that runs twin, camera and tracking (this file's
      # stacks, the campaign's cells); set png where frames cross hosts (tracking elsewhere than the twin)
      MF_TWIN_ENCODING: ${MF_TWIN_ENCODING:-rgb8}
    healthcheck: {<<: *alive-check, test: [CMD, python, -m, deploy.probe, alive, twin]}
    depends_on:
      router: {condition: service_healthy, required: false}
      rerun: {condition: service_healthy, required: false}
    restart: on-failure

  camera:
    <<: *mf-service
    profiles: [stack]
    command: [mirrorfield, serve, camera]
    environment:
      <<: *bus-env
      MF_CAMERA_SOURCE: ${MF_CAMERA_SOURCE:-bus}  # relay the twin service's frames
      MF_CAMERA_FPS: ${MF_CAMERA_FPS:-10}
    healthcheck: {<<: *alive-check, test: [CMD, python, -m, deploy.probe, alive, camera]}
    depends_on:
      router: {condition: service_healthy, required: false}
      rerun: {condition: service_healthy, required: false}
    restart: on-failure

  tracking:
    <<: *mf-service
    profiles: [stack]
    command: [mirrorfield, serve, tracking]
    environment:
      <<: *bus-env
      # calibrated from the twin's checkerboard at first start, kept across runs, redone when the cameras change
      MF_STEREO_CALIBRATION: ${MF_STEREO_CALIBRATION:-../var/calibration/stereo.npz}
    healthcheck: {<<: *alive-check, test: [CMD, python, -m, deploy.probe, alive, tracking]}
    depends_on:
      router: {condition: service_healthy, required: false}
      rerun: {condition: service_healthy, required: false}
      camera: {condition: service_started}
    restart: on-failure

  cognition:
    <<: *mf-service
    profiles: [stack]
    command: [mirrorfield, serve, cognition]
    environment:
      <<: *bus-env
      MF_COGNITION_WEIGHTS: ${MF_COGNITION_WEIGHTS:-../var/cognition/links.npz}  # the links train persisted
    healthcheck: {<<: *alive-check, test: [CMD, python, -m, deploy.probe, alive, cognition]}
    depends_on:
      router: {condition: service_healthy, required: false}
      rerun: {condition: service_healthy, required: false}
    restart: on-failure

  planner:
    <<: *mf-service
    profiles: [stack]
    command: [mirrorfield, serve, planner]
    environment:
      <<: *bus-env
      MF_PLANNER_CACHE: ${MF_PLANNER_CACHE:-../var/planner}   # the posture network, built once
    healthcheck: {<<: *alive-check, test: [CMD, python, -m, deploy.probe, alive, planner]}
    depends_on:
      router: {condition: service_healthy, required: false}
      rerun: {condition: service_healthy, required: false}
    restart: on-failure

  trial:
    <<: *mf-service
    profiles: [stack]
    command: [mirrorfield, serve, trial]
    environment: {<<: *bus-env}
    healthcheck: {<<: *alive-check, test: [CMD, python, -m, deploy.probe, alive, trial]}
    depends_on:
      twin: {condition: service_healthy}
      camera: {condition: service_healthy}
      tracking: {condition: service_healthy}
      cognition: {condition: service_healthy}
      planner: {condition: service_healthy}
    restart: on-failure
