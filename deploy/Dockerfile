# The mirrorfield image, one for every service of deploy/compose.yaml: Debian 12 (bookworm), Mesa lavapipe
# from bookworm-backports, the project in /app/.venv, installed by deploy/setup.sh exactly as on a machine.
# Build once, from the repository root (deploy/Dockerfile.dockerignore keeps venvs and runs out):
#   docker build -f deploy/Dockerfile -t mirrorfield:latest .
#   MF_RUN_ID=run-$(date -u +%Y%m%d-%H%M%S) docker compose -f deploy/compose.yaml --profile stack up
# Layer order keeps the slow layers cached: system packages and every dependency are installed from
# pyproject.toml and setup.sh alone (they change rarely); the source comes last, so an edit to the code
# only re-runs a `pip install --no-deps` of the project itself (seconds).
FROM debian:bookworm-slim

ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONUNBUFFERED=1 \
    MF_VENV=/app/.venv

# setup.sh installs the Vulkan loader, lavapipe and the virtual environment; python itself comes first.
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates \
 && rm -rf /var/lib/apt/lists/*

# Slow layer: Vulkan, lavapipe, the venv and all dependencies (the project itself is still empty here; the
# render check at the end of setup.sh proves SAPIEN works in the image).
COPY pyproject.toml README.md /app/
COPY deploy/setup.sh deploy/check_render.py /app/deploy/
RUN bash /app/deploy/setup.sh \
 && rm -rf /var/lib/apt/lists/* /root/.cache/pip

# Fast layer: the source, and the project installed over the cached environment without its dependencies.
COPY . /app
RUN /app/.venv/bin/python -m pip install -q --no-deps -e /app \
 && rm -rf /root/.cache/pip

# Not root: the services need to write only under /app/var (compose.yaml mounts the host's var/ there;
# compose `user:` can match the host's owner of those directories).
RUN useradd --system --uid 10001 --home-dir /app --no-create-home mirrorfield \
 && mkdir -p /app/var/runs /app/var/cognition /app/var/planner /app/var/calibration /app/var/certs \
 && chown -R mirrorfield /app/var
USER 10001

ENV PATH=/app/.venv/bin:$PATH
# compose.yaml's relative paths (zenoh/*.json5, ../var/...) are relative to deploy/, here as under the launcher.
WORKDIR /app/deploy
CMD ["mirrorfield", "serve", "router"]
