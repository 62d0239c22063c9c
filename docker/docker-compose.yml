# The distributed program with one service per node group (bangbang_acme/services.py): replay,
# counter, learner, actors (scaled) and an evaluator on a network of their own, marked internal,
# each finding the others by service name; the run directory a named volume that all of them
# mount; TensorBoard the one published port, on 127.0.0.1. From the repository root:
#
#   docker-compose -f docker/docker-compose.yml up -d --scale actor=2
#   TRAIN_ARGS="--task walker:walk --head gaussian --seed 1" RUN_NAME=walker-gaussian-s1 \
#       docker-compose -f docker/docker-compose.yml up -d --scale actor=2
#   docker-compose -f docker/docker-compose.yml stop    # every node writes its final checkpoint
#   docker-compose -f docker/docker-compose.yml up -d   # `init` checks the run; the nodes resume
#   open http://127.0.0.1:6006
#
# At the run's step limit every node stops by itself (exit code 0). Where Docker Hub cannot be
# reached, set BBA_BASE, BBA_BUILD_BASE and BBA_PIP_CERT to what docker/make_local_base.sh made
# (docker/compose_test.sh does). On several hosts: docs/docker.md.
x-node: &node
  build:
    context: ..
    dockerfile: docker/Dockerfile
    network: host
    args:
      BASE: ${BBA_BASE:-python:3.10.13-slim-bookworm}
      BUILD_BASE: ${BBA_BUILD_BASE:-python:3.10.13-bookworm}
      PIP_CERT: ${BBA_PIP_CERT:-}
  image: ${BBA_IMAGE:-bangbang-acme}
  init: true                 # a real PID 1: SIGTERM reaches the node, zombies are reaped
  stop_grace_period: 60s     # the learner's and replay's final checkpoints
  entrypoint: ["bangbang-node"]
  shm_size: 1gb
  volumes:
    - runs:/runs
  networks: [nodes]
  environment: &environment
    BBA_RUN_DIR: /runs/${RUN_NAME:-cartpole_swingup-bang_bang}
    BBA_REPLAY_ADDRESS: replay:8000
    BBA_COUNTER_ADDRESS: counter:8001
    BBA_LEARNER_ADDRESS: learner:8002
    BBA_BIND_ALL_INTERFACES: "1"   # the peers are other containers; the network is internal
    BBA_CHECKPOINT_MINUTES: ${CHECKPOINT_MINUTES:-10}

services:
  init:                      # writes the run's config, or checks it to resume; then exits
    <<: *node
    command: ["init"]
    environment:
      <<: *environment
      BBA_ARGS: ${TRAIN_ARGS:---config configs/cartpole_swingup.toml --head bang_bang}
  counter:
    <<: *node
    command: ["counter"]
    depends_on:
      init: {condition: service_completed_successfully}
  replay:
    <<: *node
    command: ["replay"]
    depends_on:
      init: {condition: service_completed_successfully}
      counter: {condition: service_started}
  learner:
    <<: *node
    command: ["learner"]
    depends_on: [replay, counter]
  actor:
    <<: *node
    command: ["actor"]
    depends_on: [learner]
    environment:
      <<: *environment
      BBA_ACTOR_NAME: host   # a replica's id follows its container's host name
  evaluator:
    <<: *node
    command: ["evaluator"]
    depends_on: [learner]
  tensorboard:
    <<: *node
    entrypoint: ["tensorboard", "--logdir", "/runs", "--host", "0.0.0.0", "--port", "6006"]
    command: []
    volumes:
      - runs:/runs:ro
    networks: [web]
    ports:
      - "127.0.0.1:6006:6006"  # reachable from this machine only

networks:
  nodes:
    internal: true           # no route out: the nodes talk to each other only
  web: {}

volumes:
  runs: {}
