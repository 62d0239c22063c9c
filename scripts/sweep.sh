#!/usr/bin/env bash
# The benchmark sweep (configs/protocol.toml) in the background at nice 19, resumable.
#
#   scripts/sweep.sh start [COMMIT]   start or resume it (default: the commit it last ran, else HEAD);
#                                     with BBA_SWEEP_UNTIL=HH:MM it starts no run that is not
#                                     expected to end by then (a session's end: no run is cut)
#   scripts/sweep.sh status           each run: done / partial / missing, and the time left
#   scripts/sweep.sh stop             SIGINT: the running run writes its final checkpoint
#   scripts/sweep.sh export           copy the complete runs' data into docs/results/ and redraw
#                                     (with this tree's analysis code); histograms and
#                                     disturbances analyse the heads runs (rollouts kept per run);
#                                     algorithms takes the PPO and SAC runs trained into the same
#                                     runs folder (bangbang-study algorithms --runs_dir ...)
#
# It trains from a snapshot of COMMIT (a git worktree in $BBA_SWEEP_DIR/src), not from this
# working tree, so edits here never change what a running sweep trains; every run records the
# commit of each of its stretches (provenance.json). Runs live in $BBA_SWEEP_DIR/runs (default
# ~/bangbang-sweep), outside the working tree, and so does its own venv ($BBA_SWEEP_DIR/venv, the
# snapshot installed editable), so that rebuilding this tree's .venv never breaks a running
# sweep. A run that docs/results/ already holds complete (committed data, e.g. from a machine
# whose runs folder is gone) is done: not trained again (`bangbang-study --committed`), and
# `export` keeps it even where the runs folder holds another training of it (a cloning
# teacher, retrained for its checkpoint), unless its folder there is deleted. The
# studies it runs, in order: $BBA_SWEEP_STUDIES
# (default "heads sparse"); a run both share (e.g. walker's dense one) trains once.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
SWEEP=${BBA_SWEEP_DIR:-$HOME/bangbang-sweep}
STUDIES=${BBA_SWEEP_STUDIES:-heads sparse}
PY=$SWEEP/venv/bin/python
[ -x "$PY" ] || PY=$ROOT/.venv/bin/python  # a sweep started before it had its own venv
mkdir -p "$SWEEP"

study() {  # study NAME ARGS...: the study command from the snapshot
  local name=$1; shift
  (cd "$SWEEP/src" && PYTHONPATH="$SWEEP/src" "$PY" launch/run_study.py "$name" \
     --runner distributed --runs_dir "$SWEEP/runs" --out "$SWEEP/studies" \
     --committed "$ROOT/docs/results" ${BBA_SWEEP_UNTIL:+--until "$BBA_SWEEP_UNTIL"} "$@")
}

running() { [ -f "$SWEEP/pid" ] && kill -0 "$(cat "$SWEEP/pid")" 2>/dev/null; }

until_time() {  # until_time TIME: as --until reads it (HH:MM is its next occurrence), absolute
  local t
  # The forms --until takes; `date -d` alone reads more (`6h` is 06:00 in military zone H).
  if ! [[ $1 =~ ^[0-9]{1,2}:[0-9]{2}$|^[0-9]{4}-[0-9]{2}-[0-9]{2}[T\ ][0-9]{2}:[0-9]{2}(:[0-9]{2})?$ ]] \
      || ! t=$(date -d "$1" +%s 2>/dev/null); then
    echo "sweep: BBA_SWEEP_UNTIL=$1 is not a time: give HH:MM (e.g. 06:20) or an ISO date and" \
      "time (e.g. 2026-12-17T06:20)" >&2
    return 1
  fi
  # `date -d 00:30` is today's 00:30, past once the clock has gone by it: a sweep started at
  # 21:58 with BBA_SWEEP_UNTIL=00:30 started no run (2026-12-19). Past midnight is tomorrow's.
  if [[ $1 =~ ^[0-9]{1,2}:[0-9]{2}$ ]] && [ "$t" -le "$(date +%s)" ]; then t=$((t + 86400)); fi
  date -d "@$t" +%FT%T
}

case "${1:-}" in
  start)
    if running; then echo "sweep: already running (pid $(cat "$SWEEP/pid"))"; exit 0; fi
    commit=${2:-$(cat "$SWEEP/commit" 2>/dev/null || git rev-parse HEAD)}
    commit=$(git rev-parse "$commit")
    if [ "$(git -C "$SWEEP/src" rev-parse HEAD 2>/dev/null || true)" != "$commit" ]; then
      rm -rf "$SWEEP/src"; git worktree prune
      git worktree add --detach "$SWEEP/src" "$commit" >/dev/null
    fi
    (cd "$SWEEP/src" && BBA_VENV="$SWEEP/venv" bash scripts/setup_env.sh)
    echo "$commit" > "$SWEEP/commit"
    if [ -n "${BBA_SWEEP_UNTIL:-}" ]; then  # one absolute time for every study of the sweep
      BBA_SWEEP_UNTIL=$(until_time "$BBA_SWEEP_UNTIL"); export BBA_SWEEP_UNTIL
      echo "sweep: starting no run that is not expected to end by $BBA_SWEEP_UNTIL"
    fi
    echo "sweep: training from $commit in $SWEEP (log: $SWEEP/sweep.log)"
    # Its own session (process group), so that `stop` reaches every process of it and nothing
    # else; nice 19 from the start, inherited by every node of every run.
    setsid nice -n 19 bash "$0" _run >> "$SWEEP/sweep.log" 2>&1 < /dev/null &
    echo $! > "$SWEEP/pid"
    ;;
  _until) until_time "$2" ;;  # what BBA_SWEEP_UNTIL=$2 means now (tests/test_study_mechanics.py)
  _run)
    # A new session is a new scheduler autogroup where the kernel has them
    # (/proc/sys/kernel/sched_autogroup_enabled): CPU is then shared fairly between sessions
    # whatever their processes' nice values, and the sweep took half the cores from a benchmark
    # in another session (measured: a 5120x256x256 matmul 5.0 ms beside it, 2.5 ms with this).
    # The autogroup's own nice value is what makes the sweep yield. Set here, from inside the
    # new session: set by `start` through /proc/$!/autogroup it could run before setsid() had
    # made the session, and then gave nice 19 to the caller's autogroup instead (2026-12-16:
    # the sweep's learner took 128 % CPU, the tests beside it 27 %).
    if [ -w /proc/self/autogroup ]; then echo 19 > /proc/self/autogroup; fi
    for name in $STUDIES; do
      echo "== $name $(date -u +%FT%TZ)"
      study "$name" || { echo "sweep: $name stopped (exit $?)"; exit 1; }
    done
    echo "== sweep complete $(date -u +%FT%TZ)" ;;
  status)
    running && echo "sweep: running (pid $(cat "$SWEEP/pid"), commit $(cat "$SWEEP/commit")," \
      "$(cat "/proc/$(cat "$SWEEP/pid")/autogroup" 2>/dev/null || echo 'no autogroup'))" \
      || echo "sweep: not running"
    for name in $STUDIES; do
      echo "== $name"
      "$PY" "$SWEEP/src/launch/run_study.py" "$name" --status --runner distributed \
        --runs_dir "$SWEEP/runs" --out "$SWEEP/studies" --committed "$ROOT/docs/results"
    done ;;
  stop)
    if running; then
      group=$(cat "$SWEEP/pid")
      # The loop and a study command from before it took SIGINT back (2026-12-16) ignore SIGINT
      # (bash starts background jobs so): end them first, so that no next run starts; then
      # SIGINT to the group gives the running run its ordered stop and final checkpoints.
      pkill -TERM -g "$group" -f "sweep.sh _run" || true
      pkill -TERM -g "$group" -f "launch/run_study.py" || true
      kill -INT -- "-$group" 2>/dev/null || true
      echo "sweep: asked to stop; the running run checkpoints and exits (a minute or so)"
    else
      echo "sweep: not running"
    fi ;;
  export)  # with this tree's analysis code (not the snapshot's), from the sweep's runs
    bash scripts/setup_env.sh
    for name in $STUDIES histograms disturbances algorithms; do
      "$ROOT/.venv/bin/python" launch/run_study.py "$name" --no_train \
        --runs_dir "$SWEEP/runs" --out "$ROOT/docs/results" --committed "$ROOT/docs/results"
    done ;;
  *) sed -n '2,/^set -euo/p' "$0" | grep '^#'; exit 2 ;;
esac
