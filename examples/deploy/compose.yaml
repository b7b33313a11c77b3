# PostgreSQL, three swarmgear-server replicas sharing its studies, and Envoy in front of them
# (gRPC-aware: HTTP/2 to each replica, round-robin per call, gRPC health checks). Planners
# connect to Envoy on :50051 as to one server (the dashboard is on the same port, any replica
# answers it). See README.md in this directory for what it does and does not give you.
#
#   docker build -t swarmgear-server -f examples/deploy/Dockerfile .
#   docker compose -f examples/deploy/compose.yaml up
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: swarmgear
      POSTGRES_PASSWORD: swarmgear
      POSTGRES_DB: swarmgear
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "swarmgear"]
      interval: 2s
      retries: 30
    volumes:
      - studies:/var/lib/postgresql/data

  replica-1: &replica
    image: swarmgear-server
    depends_on:
      postgres:
        condition: service_healthy
    environment:
      SWARMGEAR_ADDR: 0.0.0.0:50051
      SWARMGEAR_STORE: postgres://swarmgear:swarmgear@postgres:5432/swarmgear
      # Units this replica runs at once: its core count (the simulator is single-threaded per unit).
      SWARMGEAR_WORKERS: "2"
      SWARMGEAR_LEASE_S: "10"
      SWARMGEAR_TOKEN_FILE: /run/secrets/swarmgear_token
      SWARMGEAR_LOG_FORMAT: json
    secrets: [swarmgear_token]
  replica-2: *replica
  replica-3: *replica

  envoy:
    image: envoyproxy/envoy:v1.31-latest
    depends_on: [replica-1, replica-2, replica-3]
    ports:
      - "50051:50051"
    volumes:
      - ./envoy.yaml:/etc/envoy/envoy.yaml:ro

secrets:
  swarmgear_token:
    file: ./token.txt

volumes:
  studies:
