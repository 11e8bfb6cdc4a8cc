# The broker's image: the broker, the migration job, the emulator, the robot agent and the
# zenoh router entry point are all `elevator-broker` sub-commands (docs/deploy.md).
# Two stages: the builder makes the virtual environment; the final image copies it, runs as
# an unprivileged user and holds no secret (they come at run time: docker-compose.yml).
ARG PYTHON_IMAGE=python:3.11.11-slim-bookworm

FROM ${PYTHON_IMAGE} AS builder
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/venv
WORKDIR /src
# the dependencies first, so that a code change does not reinstall them
COPY pyproject.toml README.md ./
RUN mkdir -p broker && touch broker/__init__.py \
    && /opt/venv/bin/pip install . && /opt/venv/bin/pip uninstall -y fleet-elevator-broker
COPY broker broker
COPY elevator_adapters elevator_adapters
COPY robot_agent robot_agent
COPY site_model site_model
COPY fleet_tasks fleet_tasks
COPY migrations migrations
RUN /opt/venv/bin/pip install --no-deps .

FROM ${PYTHON_IMAGE}
RUN groupadd --system --gid 10001 broker \
    && useradd --system --uid 10001 --gid broker --home-dir /app --shell /usr/sbin/nologin broker
COPY --from=builder /opt/venv /opt/venv
WORKDIR /app
COPY examples examples
COPY deploy deploy
RUN mkdir -p /app/data examples/paper-building/maps \
    && chown broker:broker /app/data examples/paper-building/maps
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    NUMBA_CACHE_DIR=/app/data/numba
USER broker
# REST API and event stream; the robot API is on the zenoh router (or 7447 as an embedded peer)
EXPOSE 8000 7447
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2)"]
ENTRYPOINT ["elevator-broker"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
