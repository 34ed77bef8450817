# firefleet in a container: the same pinned pip environment that `make` builds, so the image
# runs what CI tests. Build from the repository root:
#   docker build -f docker/Dockerfile -t firefleet .
#   docker run --rm -v "$PWD/out:/firefleet/out" firefleet make demo
FROM python:3.11-slim-bookworm

RUN apt-get update \
    && apt-get install -y --no-install-recommends make \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /firefleet
# Dependencies first, so that editing the sources does not reinstall them.
COPY requirements.txt ./
RUN python -m venv .venv \
    && .venv/bin/python -m pip install --no-cache-dir -r requirements.txt
COPY . .
RUN make PYTHON=python venv

ENV PATH=/firefleet/.venv/bin:$PATH \
    RERUN_TELEMETRY_ENABLED=false \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
CMD ["firefleet", "--help"]
