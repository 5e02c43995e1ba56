#!/usr/bin/env bash
# Runs both compose set-ups as a user would, with the faults docs/deployment.md says they
# survive, and checks that each run completes and learns. Needs a Linux Docker host with compose
# (v2 plugin or docker-compose v1); faults are SIGKILLs sent from the host to a container's
# process, as a crash or the OOM killer would. Not part of CI (CI has no Docker engine); about 2
# minutes after the image is built.
#
#   deploy/compose/check.sh local    compose.yaml: learner and 2 actor containers on the host's
#                                    shared memory; actor-1 killed mid-run (restarted by docker)
#   deploy/compose/check.sh remote   remote.yaml: a learner host and an actor host sharing no
#                                    IPC; the actor host killed, its network link cut past the
#                                    lease, then the learner host killed (auto-resumed)
#   deploy/compose/check.sh          both
#
# Each run is the swing-up's full 2M steps (977 iterations); it must end with "run finished",
# not interrupted, and must have solved the task: a 10-iteration mean return of 800 (a random
# policy scores about -900); then every actor must exit 0 and stay down. Every container's log and the run's metrics.jsonl are kept in
# $CHECK_LOGS (default: a new temporary directory).
set -euo pipefail
cd "$(dirname "$0")"

if docker compose version >/dev/null 2>&1; then
    compose=(docker compose)
else
    compose=(docker-compose)
fi
iterations=977
solve_threshold=800
logs=${CHECK_LOGS:-$(mktemp -d)}
mkdir -p "$logs"
project=
source ../check-common.sh

# compose FILE PROJECT ARGS...
dc() {
    local file=$1 project=$2
    shift 2
    "${compose[@]}" -p "$project" -f "$file" "$@"
}

container() { dc "$1" "$2" ps -q "$3"; }

# await_iteration CONTAINER N
await_iteration() { await_log "$1" "\"message\":\"iteration\",\"iteration\":$2,"; }

# kill_process CONTAINER: SIGKILL to the container's main process, from the host.
kill_process() {
    local pid
    pid=$(docker inspect -f '{{.State.Pid}}' "$1")
    [ "$pid" -gt 0 ] || fail "container $1 has no running process"
    kill -KILL "$pid"
}

# finish FILE: keeps every container's log, then takes the set-up down.
finish() {
    dc "$1" $project logs --no-color >"$logs/$project.log" 2>&1
    echo "  logs: $logs/$project.log"
    dc "$1" $project down -v >/dev/null 2>&1
    project=
    left_up=
}

# finished LEARNER: waits for the run's end and checks its summary line.
finished() {
    await_log "$1" '"message":"run finished"'
    local line
    line=$(docker logs "$1" 2>&1 | grep '"message":"run finished"' | tail -1)
    grep -q "\"iterations\":$iterations," <<<"$line" || fail "run ended early: $line"
    grep -q '"interrupted":false' <<<"$line" || fail "run interrupted: $line"
    local metrics="$logs/$project.metrics.jsonl" solved
    docker cp "$1:/home/ppo/runs/ppo-main/metrics.jsonl" "$metrics"
    # The solve criterion (docs/deployment.md): the mean of 10 consecutive iterations reaches 800.
    solved=$(awk -v threshold="$solve_threshold" '
        match($0, /"charts\/episodic_return":-?[0-9.eE+-]+/) {
            window[n++ % 10] = substr($0, RSTART + 25, RLENGTH - 25) + 0
            if (n >= 10 && step == "") {
                sum = 0
                for (i in window) sum += window[i]
                if (sum / 10 >= threshold && match($0, /"global_step":[0-9]+/))
                    step = substr($0, RSTART + 14, RLENGTH - 14)
            }
        }
        END { print step }' "$metrics")
    [ -n "$solved" ] || fail "the 10-iteration mean return never reached $solve_threshold ($metrics)"
    echo "  run finished: $iterations iterations; 10-iteration mean ≥ $solve_threshold at step" \
        "$solved; last return $(grep -oE '"last_return":-?[0-9.]+' <<<"$line" | cut -d: -f2)"
}

# stays_down ACTOR...: once the run is over each actor exits 0, which restart: on-failure leaves
# down (an actor that waited for a learner that will not come would exit 75 and start again).
stays_down() {
    local actor code
    for actor in "$@"; do
        code=$(timeout 60 docker wait "$actor") || fail "$actor still runs 60 s after the run ended"
        [ "$code" -eq 0 ] || fail "$actor exited $code after the run ended"
    done
    echo "  the actors exited 0 after the run and stay down"
}

# admitted LEARNER ACTOR INCARNATION: waits for that admission line.
admitted() {
    await_log "$1" "\"message\":\"actor admitted\",\"actor\":$2,\"pid\":[0-9]+,\"incarnation\":$3"
    echo "  actor $2 admitted as incarnation $3"
}

check_local() {
    project=ppo-check-local
    left_up="the containers of $project"
    local file=compose.yaml
    echo "local: $file"
    dc $file $project down -v --remove-orphans >/dev/null 2>&1 || true
    dc $file $project up -d --build
    local learner actor0 actor1
    learner=$(container $file $project learner)
    actor0=$(container $file $project actor-0)
    actor1=$(container $file $project actor-1)
    admitted "$learner" 0 0
    admitted "$learner" 1 0
    await_iteration "$learner" 100
    echo "  killing actor-1 at iteration 100"
    kill_process "$actor1"
    admitted "$learner" 1 1
    finished "$learner"
    stays_down "$actor0" "$actor1"
    finish $file
}

check_remote() {
    project=ppo-check-remote
    left_up="the containers of $project"
    local file=remote.yaml
    echo "remote: $file"
    [ -f ppo.key ] || fail "deploy/compose/ppo.key is missing: create it as remote.yaml says"
    dc $file $project down -v --remove-orphans >/dev/null 2>&1 || true
    dc $file $project up -d --build
    local learner actor network
    learner=$(container $file $project learner)
    actor=$(container $file $project actor-host-1)
    network="${project}_wan"
    admitted "$learner" 1 0
    # No IPC in common: the actor host holds its own domain's files, none of the learner's.
    local shared
    shared=$(docker exec "$actor" ls /dev/shm | grep -c '^iox2_ppo_ppo-main\._' || true)
    [ "$shared" -eq 0 ] || fail "the actor host sees $shared of the learner's shared-memory files"
    echo "  the actor host maps none of the learner's shared memory"

    await_iteration "$learner" 100
    echo "  killing the actor host's process at iteration 100"
    kill_process "$actor"
    admitted "$learner" 1 1

    await_iteration "$learner" 300
    echo "  cutting the actor host's link for 10 s at iteration 300"
    docker network disconnect "$network" "$actor"
    sleep 10 # the outage itself: longer than the 3 s lease
    docker network connect --alias actor-host-1 "$network" "$actor"
    admitted "$learner" 1 2

    await_iteration "$learner" 500
    echo "  killing the learner host's process at iteration 500"
    kill_process "$learner"
    await_log "$learner" '"message":"resuming from the checkpoint"'
    echo "  the learner host restarted and resumed"
    finished "$learner"
    local batches
    batches=$(remote_batches "$learner") # set -e: a failure there ends the check
    echo "  $batches batches came over TCP since the learner's restart"
    stays_down "$actor"
    finish $file
}

run_checks "$@"
