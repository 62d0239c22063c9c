# bangbang-acme: the locked Python 3.10 stack (Launchpad, Reverb, TF 2.8 CPU, JAX) in one image.
# Build from the repository root:  docker build -f docker/Dockerfile -t bangbang-acme .

# The loopback library (bangbang_acme/loopback.c) that keeps the nodes' servers on localhost,
# built where a compiler is (the slim image has none) and handed over in BBA_LOOPBACK_LIB.
FROM python:3.10 AS loopback
COPY bangbang_acme/loopback.c /src/loopback.c
RUN cc -shared -fPIC -O2 -o /src/loopback.so /src/loopback.c -ldl

FROM python:3.10-slim
COPY --from=loopback /src/loopback.so /usr/local/lib/bangbang-loopback.so

# libEGL/libGL: dm_control loads a headless renderer at import (we never render in training).
RUN apt-get update && apt-get install -y --no-install-recommends libegl1 libgl1 \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 trainer
WORKDIR /home/trainer/bangbang-acme

# The lock first, so that code changes do not reinstall it. --no-deps: the lock is complete.
COPY requirements/ requirements/
RUN pip install --no-cache-dir --no-deps -r requirements/lock.txt

COPY --chown=trainer:trainer . .
RUN pip install --no-cache-dir --no-deps -e .

USER trainer
ENV MUJOCO_GL=egl TF_CPP_MIN_LOG_LEVEL=2 XLA_PYTHON_CLIENT_PREALLOCATE=false PYTHONUNBUFFERED=1 \
    BBA_LOOPBACK_LIB=/usr/local/lib/bangbang-loopback.so
ENTRYPOINT ["docker/entrypoint.sh"]
CMD ["--config", "configs/cartpole_swingup.toml", "--num_actors", "2"]
