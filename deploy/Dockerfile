# The mirrorfield image: Debian 12 (bookworm), Mesa lavapipe from bookworm-backports, the project in
# /app/.venv, installed by deploy/setup.sh exactly as on a machine (it ends by rendering one picture).
# Build from the repository root (deploy/Dockerfile.dockerignore keeps venvs and runs out):
#   docker build -f deploy/Dockerfile -t mirrorfield:latest .
#   docker compose -f deploy/compose.yaml --profile stack up          (the same stack as `mirrorfield up`)
FROM debian:bookworm-slim

ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONUNBUFFERED=1 \
    MF_VENV=/app/.venv

# setup.sh installs the Vulkan loader, lavapipe and the virtual environment; python itself comes first.
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates \
 && rm -rf /var/lib/apt/lists/*

COPY . /app
RUN bash /app/deploy/setup.sh \
 && rm -rf /var/lib/apt/lists/* /root/.cache/pip

ENV PATH=/app/.venv/bin:$PATH
# compose.yaml's relative paths (zenoh/*.json5) are relative to deploy/, here as under the launcher.
WORKDIR /app/deploy
CMD ["mirrorfield", "serve", "router"]
