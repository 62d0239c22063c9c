# bangbang-acme: the locked Python 3.10 stack (Launchpad, Reverb, TF 2.8 CPU, JAX) in one image,
# for every service of docker/docker-compose.yml. Build from the repository root:
#   docker build -f docker/Dockerfile -t bangbang-acme .
# Where Docker Hub cannot be reached, docker/make_local_base.sh makes BASE and BUILD_BASE here.

# The public bases, pinned to the CPython release the project is tested with (3.10.13) and to
# Debian bookworm, the release make_local_base.sh takes from the machine's apt source.
ARG BASE=python:3.10.13-slim-bookworm
ARG BUILD_BASE=python:3.10.13-bookworm

# The loopback library (bangbang_acme/loopback.c), built where a compiler is and handed over in
# BBA_LOOPBACK_LIB: the one-container program (bangbang-launch) keeps its servers on localhost.
FROM ${BUILD_BASE} AS loopback
COPY bangbang_acme/loopback.c /src/loopback.c
RUN cc -shared -fPIC -O2 -o /src/loopback.so /src/loopback.c -ldl

FROM ${BASE}
# A CA bundle for pip, where the machine's network needs its own (make_local_base.sh copies it).
ARG PIP_CERT=
ARG UID=1000
COPY --from=loopback /src/loopback.so /usr/local/lib/bangbang-loopback.so

# libEGL/libGL: dm_control loads a headless renderer at import (we never render in training).
RUN if ! ldconfig -p | grep -q libEGL.so.1; then \
      apt-get update && apt-get install -y --no-install-recommends libegl1 libgl1 \
      && rm -rf /var/lib/apt/lists/*; fi

# The run directory: a volume mounted here starts owned by the user the nodes run as.
RUN useradd --create-home --uid "$UID" trainer && mkdir /runs && chown trainer:trainer /runs
WORKDIR /home/trainer/bangbang-acme

# The lock first, so that code changes do not reinstall it. --no-deps: the lock is complete.
COPY requirements/ requirements/
RUN env ${PIP_CERT:+PIP_CERT=$PIP_CERT} python -m pip install --no-cache-dir \
      --disable-pip-version-check --no-deps -r requirements/lock.txt

COPY --chown=trainer:trainer . .
RUN env ${PIP_CERT:+PIP_CERT=$PIP_CERT} python -m pip install --no-cache-dir \
      --disable-pip-version-check --no-deps --no-build-isolation -e .

USER trainer
ENV MUJOCO_GL=egl TF_CPP_MIN_LOG_LEVEL=2 XLA_PYTHON_CLIENT_PREALLOCATE=false PYTHONUNBUFFERED=1 \
    BBA_LOOPBACK_LIB=/usr/local/lib/bangbang-loopback.so
ENTRYPOINT ["docker/entrypoint.sh"]
CMD ["--config", "configs/cartpole_swingup.toml", "--num_actors", "2"]
