# The broker and what it needs, on one host (docs/deploy.md). Secrets are compose secrets
# made by deploy/make-secrets.sh (deploy/secrets/, never committed); settings are the
# broker's BROKER_* variables (docs/api.md, Settings). The emulated building and its robots
# run under the `demo` profile:
#   deploy/make-secrets.sh && docker compose --profile demo up -d
# tests/deploy/ validates this file with `docker-compose config` and runs the same services,
# with this file's environment, as processes on the loopback.

x-broker-image: &broker-image
  image: fleet-elevator-broker:0.1.0
  build: .

# what every process of the broker's image reads: the one place the broker's settings are set
x-broker-env: &broker-env
  BROKER_SITE_FILE: /app/deploy/demo-site.yaml
  BROKER_DATABASE__URL: postgresql+asyncpg://broker@postgres:5432/broker
  BROKER_DATABASE__PASSWORD_FILE: /run/secrets/postgres_password
  BROKER_LIVE__REDIS_URL: redis://redis:6379/0
  BROKER_ZENOH__MODE: client
  BROKER_ZENOH__CONNECT: '["tcp/zenoh-router:7448"]'

# what a broker replica reads besides (docs/deploy.md, "Scaling out"): replicas on, the MQTT
# bridge (only the arbiter's runs); each replica adds its own BROKER_REPLICA__ID and
# BROKER_REPLICA__ADVERTISE_URL (its service name: where the other replica reaches it)
x-replica-env: &replica-env
  <<: *broker-env
  BROKER_REPLICA__ENABLED: "true"
  BROKER_MQTT_BRIDGE__URL: mqtt://mosquitto:1883
  BROKER_MQTT_BRIDGE__PREFIX: fleet-broker

# one broker replica: all but its environment, port and volume
x-replica: &replica
  <<: *broker-image
  command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
  secrets: [postgres_password]
  depends_on:
    migrate: {condition: service_completed_successfully}
    redis: {condition: service_healthy}
    mosquitto: {condition: service_healthy}
    zenoh-router: {condition: service_healthy}
  healthcheck:  # ready: the database, Redis, and the arbiter (itself or the other) answer
    test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=2)"]
    interval: 10s
    timeout: 3s
    start_period: 30s
    retries: 3
  restart: unless-stopped

services:
  postgres:
    image: postgres:16.6-bookworm
    environment:
      POSTGRES_USER: broker
      POSTGRES_DB: broker
      POSTGRES_PASSWORD_FILE: /run/secrets/postgres_password
    secrets: [postgres_password]
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "broker", "-d", "broker"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  redis:
    image: redis:7.2.6-bookworm
    command: ["redis-server", "--appendonly", "yes"]
    volumes: [redisdata:/data]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  mosquitto:
    image: eclipse-mosquitto:2.0.20
    volumes:
      - ./deploy/mosquitto/mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
      - mosquitto-data:/mosquitto/data
    healthcheck:
      test: ["CMD", "mosquitto_sub", "-t", "$$SYS/broker/uptime", "-C", "1", "-W", "3"]
      interval: 10s
      timeout: 5s
      retries: 5
    restart: unless-stopped

  zenoh-router:
    <<: *broker-image
    command: ["zenoh-router", "--config", "/app/deploy/zenoh/router.json5"]
    secrets: [zenoh_tls_cert, zenoh_tls_key]
    ports: ["7447:7447"]  # TLS, for the robots; 7448 (plain TCP) stays on this network
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7448), 2)"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  migrate:  # one-shot: the schema up to date before any broker starts
    <<: *broker-image
    command: ["migrate"]
    environment: *broker-env
    secrets: [postgres_password]
    depends_on:
      postgres: {condition: service_healthy}
    healthcheck:  # it runs once; the brokers wait for it to have succeeded, not for this
      disable: true
    restart: "no"

  # Two broker replicas on the same PostgreSQL, Redis and zenoh router: a lease in PostgreSQL
  # makes one of them the arbiter, which drives the cars (and publishes on MQTT); the other
  # forwards the REST API to it and takes over within about 7 s when it dies (docs/deploy.md)
  broker:
    <<: *replica
    environment:
      <<: *replica-env
      BROKER_REPLICA__ID: broker
      BROKER_REPLICA__ADVERTISE_URL: http://broker:8000
    ports: ["8000:8000"]
    volumes: [broker-data:/app/data]

  broker-2:
    <<: *replica
    environment:
      <<: *replica-env
      BROKER_REPLICA__ID: broker-2
      BROKER_REPLICA__ADVERTISE_URL: http://broker-2:8000
    ports: ["8001:8000"]
    volumes: [broker-2-data:/app/data]

  emulator:  # the building: car, people and the add-on button device on tcp 7101
    <<: *broker-image
    profiles: [demo]
    command: ["emulate", "--site", "/app/deploy/demo-site.yaml", "--people-rate", "1",
              "--zenoh", "client", "--zenoh-connect", "tcp/zenoh-router:7448"]
    depends_on:
      zenoh-router: {condition: service_healthy}
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('emulator', 7101), 2)"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  robots:  # one simulated robot on its mission, with a token of its own
    <<: *broker-image
    profiles: [demo]
    environment: *broker-env
    secrets: [postgres_password]
    entrypoint: ["sh", "-c"]
    command:
      - >-
        elevator-broker maps build --site /app/deploy/demo-site.yaml &&
        exec elevator-broker agent run --site /app/deploy/demo-site.yaml --robot amr-1
        --token "$$(elevator-broker token create --robot amr-1)"
        --connect tcp/zenoh-router:7448
        --mission /app/examples/paper-building/missions/patrol.yaml
    volumes: [robot-maps:/app/examples/paper-building/maps]
    depends_on:
      broker: {condition: service_healthy}
      broker-2: {condition: service_healthy}
      emulator: {condition: service_healthy}
    healthcheck:  # its one dependency: the router's port
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('zenoh-router', 7448), 2)"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: on-failure

secrets:
  postgres_password:
    file: ./deploy/secrets/postgres_password
  zenoh_tls_cert:
    file: ./deploy/secrets/zenoh_tls_cert
  zenoh_tls_key:
    file: ./deploy/secrets/zenoh_tls_key

volumes:
  pgdata:
  redisdata:
  mosquitto-data:
  broker-data:
  broker-2-data:
  robot-maps:
