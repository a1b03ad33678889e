# crowdtrack's container image: every service (crowdtrack router | ingest | tracker |
# merger | subscribe ...) from one image; the Kubernetes manifests in deploy/k8s run it.
#
#   docker build -f deploy/container/Dockerfile -t crowdtrack:0.1 .      (from the repo root)
#
# Two stages: the compiled kernels (shared/_native.c) are built into a wheel with a C
# compiler, then only the wheel and its dependencies go into the runtime image.
FROM python:3.11-slim AS build
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY shared shared
COPY services services
RUN pip wheel --no-cache-dir --wheel-dir /wheels .

FROM python:3.11-slim
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl && rm -rf /wheels \
    && useradd --uid 10001 --create-home crowdtrack
USER 10001
WORKDIR /home/crowdtrack
# zenoh: the router's port (services connect out to it; nothing else listens)
EXPOSE 7447
ENTRYPOINT ["crowdtrack"]
CMD ["--help"]
