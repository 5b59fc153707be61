# A small stack for the launcher tests: a router, the real rerun hub and tiny bus services
# (tiny_service.py). Ports come from the test (MFT_ROUTER_PORT, MFT_RERUN_PORT): random free ports.
name: mftest

x-bus-env: &bus-env
  MF_CELL: ${MFT_CELL:-launchtest}
  MF_ZENOH_MODE: client
  MF_ZENOH_CONNECT: tcp/127.0.0.1:${MFT_ROUTER_PORT:?set by the test}

x-alive: &alive
  interval: 1s
  timeout: 1s
  retries: 1

x-mirrorfield:
  bus: *bus-env
  restart_backoff: {initial: 0.2s, max: 1s, reset_after: 5s}

services:
  router:
    command: [python, tiny_service.py, router]
    environment:
      MF_CELL: ${MFT_CELL:-launchtest}
      MF_ZENOH_MODE: router
      MF_ZENOH_LISTEN: tcp/127.0.0.1:${MFT_ROUTER_PORT}
    healthcheck:
      test: [CMD, python, -m, deploy.probe, tcp, "127.0.0.1:${MFT_ROUTER_PORT}"]
      interval: 1s
    restart: always
    stop_grace_period: 3s

  rerun:
    command: [rerun, --serve-grpc, --bind, 127.0.0.1, --port, "${MFT_RERUN_PORT:?set by the test}",
              --save, "${MF_RUN_DIR}/run.rrd"]
    healthcheck:
      test: [CMD, python, -m, deploy.probe, tcp, "127.0.0.1:${MFT_RERUN_PORT}"]
      interval: 1s
    restart: "no"
    stop_grace_period: 3s

  steady:          # on-failure; has a child process in its group
    command: [python, tiny_service.py, steady, --child]
    environment: {<<: *bus-env}
    healthcheck: {<<: *alive, test: [CMD, python, -m, deploy.probe, alive, steady]}
    depends_on: {router: {condition: service_healthy}}
    restart: on-failure
    stop_grace_period: 3s

  flaky:           # exits 3 on its first start: on-failure starts it again
    command: [python, tiny_service.py, flaky, --fail-first, "1"]
    environment: {<<: *bus-env}
    healthcheck: {<<: *alive, test: [CMD, python, -m, deploy.probe, alive, flaky]}
    depends_on: {router: {condition: service_healthy}}
    restart: on-failure:3
    stop_grace_period: 3s

  fragile:         # restart "no": once killed it stays down
    command: [python, tiny_service.py, fragile]
    environment: {<<: *bus-env}
    healthcheck: {<<: *alive, test: [CMD, python, -m, deploy.probe, alive, fragile]}
    depends_on:
      router: {condition: service_healthy}
      steady: {condition: service_healthy}
    restart: "no"
    stop_grace_period: 3s

  broken:          # only with --only broken: exits 3 at every start and must not be restarted
    profiles: [broken]
    command: [python, tiny_service.py, broken, --fail-first, "99"]
    environment: {<<: *bus-env}
    healthcheck: {<<: *alive, test: [CMD, python, -m, deploy.probe, alive, broken]}
    depends_on: {router: {condition: service_healthy}}
    restart: "no"

  stubborn:        # ignores SIGTERM: stopping it takes its grace period, then SIGKILL
    profiles: [stubborn]
    command: [python, -c, "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready', flush=True); time.sleep(600)"]
    stop_grace_period: 1500ms

  mulish:          # ignores SIGTERM for a minute: only a second Ctrl-C ends it early
    profiles: [stubborn]
    command: [python, -c, "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready', flush=True); time.sleep(600)"]
    stop_grace_period: 60s
