#!/usr/bin/env bash
# Proves a change left behaviour alone: builds two commits, trains the same seeded runs with
# each (a 60-iteration swing-up and a 20-iteration Ant, 2 actors, study preset) and compares
# metrics.jsonl (every field but wall times and pids) and every tensor of the final checkpoint.
#
#   tools/compare-seeded-runs.sh BASE [HEAD]     (HEAD defaults to the working tree's HEAD)
#
# HEAD_FLAGS adds flags to HEAD's runs only, for a default that changed on purpose: since the
# fused update became the default, compare with HEAD_FLAGS="--update-backend candle".
#
# Both commits build in one shared target dir (registry crates compile once); each commit's
# binaries are copied out before the next build. Exit 0 only if everything is identical.
set -euo pipefail
repo="$(git -C "$(dirname "$0")/.." rev-parse --show-toplevel)"
base="$(git -C "$repo" rev-parse --verify "${1:?usage: $0 BASE [HEAD]}^{commit}")"
head="$(git -C "$repo" rev-parse --verify "${2:-HEAD}^{commit}")"
work="${COMPARE_DIR:-${TMPDIR:-/tmp}/compare-seeded-runs}"
mkdir -p "$work"
export CARGO_TARGET_DIR="$work/target"

build() { # rev -> $work/bin-<rev>/{learner,actor}
    local rev="$1" tree="$work/tree-$1"
    [[ -x "$work/bin-$rev/learner" ]] && return
    rm -rf "$tree"; git -C "$repo" worktree prune
    git -C "$repo" worktree add --detach "$tree" "$rev" >/dev/null
    (cd "$tree" && cargo build --release --quiet --bin learner --bin actor)
    mkdir -p "$work/bin-$rev"
    cp "$CARGO_TARGET_DIR/release/learner" "$CARGO_TARGET_DIR/release/actor" "$work/bin-$rev/"
    git -C "$repo" worktree remove --force "$tree"
}

train() { # rev env iterations -> $work/run-<rev>-<env>
    # One run id and directory for both commits: the resolved config (inside the checkpoint)
    # names them.
    local rev="$1" env="$2" iterations="$3" dir="$work/run"
    rm -rf "$dir" "$work/run-$rev-$env"
    local extra=()
    [[ $rev == "$head" ]] && read -r -a extra <<< "${HEAD_FLAGS:-}"
    "$work/bin-$rev/learner" --actors 2 --env "$env" --seed 1 --progress never "${extra[@]}" \
        --total-steps $((iterations * 2048)) --run-id "compare-seeded-$env" --run-dir "$dir" \
        2>"$work/run-$rev-$env.log" ||
        { echo "training $env with $rev failed; see $work/run-$rev-$env.log" >&2; exit 1; }
    mv "$dir" "$work/run-$rev-$env"
}

build "$base"; build "$head"
status=0
for run in "pendulum-swingup 60" "ant 20"; do
    set -- $run
    train "$base" "$1" "$2"; train "$head" "$1" "$2"
    python3 "$repo/tools/compare_runs.py" "$work/run-$base-$1" "$work/run-$head-$1" || status=1
done
[[ $status == 0 ]] && echo "identical: ${base:0:10} and ${head:0:10}" || echo "DIFFERENT: ${base:0:10} and ${head:0:10}"
exit $status
