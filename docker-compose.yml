# The whole system in two containers: the Avatar in virtual mode, and the brain that plans the
# parry-riposte and drives it. `docker compose up --abort-on-container-exit` ends when the brain
# does; its exit status is the outcome (0: the planned parry and hit happened in PyBullet).
services:
  avatar:
    build: .
    command: ["avatar-server", "--settings", "config/virtual.toml",
              "--host", "0.0.0.0", "--port", "8000"]
    environment:
      AVATAR_TOKEN: "${AVATAR_TOKEN:-compose-demo-token}"
    ports:
      - "127.0.0.1:8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c",
             "import sys, httpx; sys.exit(httpx.get('http://127.0.0.1:8000/v1/health').status_code != 200)"]
      interval: 2s
      timeout: 2s
      retries: 30
      start_period: 5s

  brain:
    build: .
    depends_on:
      avatar:
        condition: service_healthy
    command: ["brain", "run", "config/scenarios/parry-riposte.yaml",
              "--avatar", "http://avatar:8000", "--token", "${AVATAR_TOKEN:-compose-demo-token}",
              "--out", "out"]
    volumes:
      - ./out:/app/out
