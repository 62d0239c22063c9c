#!/usr/bin/env bash
# The training container's entrypoint: the distributed program (all nodes in this container;
# they listen on its localhost), run directory under $RUN_ROOT (a volume), --resume when
# that run already exists, so a restarted container continues instead of failing.
set -euo pipefail
RUN_ROOT="${RUN_ROOT:-/runs}"
RUN_NAME="${RUN_NAME:-cartpole_swingup-bang_bang}"
run_dir="$RUN_ROOT/$RUN_NAME"
resume=()
if [[ -f "$run_dir/config.json" ]]; then
  resume=(--resume)
fi
# exec: the launcher gets the container's SIGTERM (via `init: true`), stops the nodes and writes
# their final checkpoints within the stop grace period.
exec "${BBA_LAUNCH:-bangbang-launch}" --run_dir "$run_dir" "${resume[@]}" "$@"
