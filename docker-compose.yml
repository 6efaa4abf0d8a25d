# PoleWatch at plant scale: one Zenoh router, PostgreSQL, the API, two workers sharded by key
# expression, the diagnoser, and simulated edge agents. Host ports are published on 127.0.0.1 only.
# Validated against the compose specification by tests/deploy/test_compose.py (no daemon runs here).
# Settings reach the PoleWatch processes as POLEWATCH_* variables (schemas/settings.py), never as
# command-line arguments: the database password comes from POLEWATCH_PG_PASSWORD in the operator's
# environment or an untracked .env file beside this one (`docker compose` refuses to start without it).
name: polewatch

x-edge-env: &edge_env
  POLEWATCH_ROUTER: "tcp/zenoh:7447"
  POLEWATCH_LOG_LEVEL: "info"

x-polewatch-env: &polewatch_env
  <<: *edge_env
  POLEWATCH_DB_URL: "postgresql+psycopg://polewatch:${POLEWATCH_PG_PASSWORD:?set POLEWATCH_PG_PASSWORD}@postgres:5432/polewatch"

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    command: ["--no-multicast-scouting", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "127.0.0.1:7447:7447"
    restart: unless-stopped

  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: polewatch
      POSTGRES_PASSWORD: "${POLEWATCH_PG_PASSWORD:?set POLEWATCH_PG_PASSWORD}"
      POSTGRES_DB: polewatch
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U polewatch -d polewatch"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  api:
    build:
      context: .
      dockerfile: docker/Dockerfile.api
    environment: *polewatch_env
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      postgres:
        condition: service_healthy
      zenoh:
        condition: service_started
    restart: unless-stopped

  worker-a:
    build:
      context: .
      dockerfile: docker/Dockerfile.worker
    environment: *polewatch_env
    command: ["--mode", "client", "--keys", "pw/site-a/**",
              "--register", "auto",  # simulated edges register themselves; a plant: known + polewatch register
              # retention of the transient archive (one database: one worker prunes it for all; a run being
              # diagnosed is never pruned): 90 days, at most 20 GB compressed, oldest first
              "--keep-days", "90", "--archive-max-mb", "20000"]
    depends_on:
      postgres:
        condition: service_healthy
      zenoh:
        condition: service_started
    restart: unless-stopped

  worker-b:
    build:
      context: .
      dockerfile: docker/Dockerfile.worker
    environment: *polewatch_env
    command: ["--mode", "client", "--keys", "pw/site-b/**",
              "--register", "auto"]  # simulated edges register themselves; a plant: known + polewatch register
    depends_on:
      postgres:
        condition: service_healthy
      zenoh:
        condition: service_started
    restart: unless-stopped

  diagnoser:  # issue #16: every finished startup/coastdown diagnosed against its machine's model
    build:
      context: .
      dockerfile: docker/Dockerfile.diagnoser
    environment: *polewatch_env
    command: ["--mode", "client", "--pool", "1", "--lease-s", "120", "--nice", "19"]
    # batch work beside the real-time path: a low CPU weight against the workers' default 1024
    # (docs/worker-throughput.md: on shared cores even an idle-priority diagnoser slows them)
    cpu_shares: 128
    depends_on:
      postgres:
        condition: service_healthy
      zenoh:
        condition: service_started
    restart: unless-stopped

  edge-a1:
    build:
      context: .
      dockerfile: docker/Dockerfile.edge
    environment: *edge_env
    command: ["--site", "site-a", "--machine", "fan-1"]
    volumes:
      - edge-a1-buffer:/var/lib/polewatch
    depends_on: [zenoh]
    restart: unless-stopped

  edge-b1:
    build:
      context: .
      dockerfile: docker/Dockerfile.edge
    environment: *edge_env
    command: ["--site", "site-b", "--machine", "pump-1"]
    volumes:
      - edge-b1-buffer:/var/lib/polewatch
    depends_on: [zenoh]
    restart: unless-stopped

volumes:
  pgdata:
  edge-a1-buffer:
  edge-b1-buffer:
