# The whole system in two containers of one image: the Avatar in virtual mode, and the brain
# that plans the parry-riposte and drives it (docs/compose.md).
#
#   python scripts/build_image.py            # the wheelhouse and the image (--local-base: no registry)
#   export AVATAR_TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(24))')
#   docker compose up --abort-on-container-exit --exit-code-from brain
#
# The exit status is the brain's: 0 when the planned parry and hit happened in PyBullet.
# Host networking: the Avatar listens on the host's loopback only (127.0.0.1:$AVATAR_PORT,
# 8000 by default), the brain reaches it there, and nothing travels off the machine.
# The token comes from the environment only (no default: compose refuses to start without it);
# the entry point hands it to the brain without putting it on a command line.
x-image: &image
  image: "${FENCING_AVATAR_IMAGE:-fencing-avatar:latest}"
  build: .
  network_mode: host

services:
  avatar:
    <<: *image
    command: ["avatar-server", "--settings", "config/virtual.toml",
              "--host", "127.0.0.1", "--port", "${AVATAR_PORT:-8000}"]
    environment:
      AVATAR_TOKEN: "${AVATAR_TOKEN:?set AVATAR_TOKEN to the token the Avatar asks for}"
      AVATAR_PORT: "${AVATAR_PORT:-8000}"
    healthcheck:
      test: ["CMD", "python", "-c",
             "import os, sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:' + os.environ['AVATAR_PORT'] + '/v1/health', timeout=2).status != 200)"]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 10s

  brain:
    <<: *image
    depends_on:
      avatar:
        condition: service_healthy
    command: ["brain", "run", "config/scenarios/parry-riposte.yaml",
              "--avatar", "http://127.0.0.1:${AVATAR_PORT:-8000}", "--out", "out"]
    environment:
      AVATAR_TOKEN: "${AVATAR_TOKEN:?set AVATAR_TOKEN to the token the Avatar asks for}"
    healthcheck:
      disable: true
