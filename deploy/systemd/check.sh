#!/usr/bin/env bash
# Runs the units under a real systemd (a container with systemd as PID 1,
# deploy/systemd/check.Dockerfile), installed as their notes say, with the faults docs/deployment.md
# says they survive. Needs a Linux Docker host (run on a cgroup v1 one); not part of CI (no
# Docker engine); about a minute each after the images are built.
#
#   deploy/systemd/check.sh local    learner.service, actor@0, actor@1: actor@1 SIGKILLed mid-run
#                                    (Restart=on-failure brings it back as the id's next
#                                    incarnation), then the learner SIGKILLed (restarted after
#                                    RestartSec, --auto-resume continues from its checkpoint, the
#                                    actors exit 75, are restarted and continue their episodes)
#   deploy/systemd/check.sh remote   remote-actor@1 on an actor host, the learner (with one
#                                    local actor) on another container, over TCP with the run's
#                                    key: the remote actor's process SIGKILLed mid-run
#   deploy/systemd/check.sh          both
#
# Each run must finish its 977 iterations uninterrupted; then every actor unit must exit 0 and
# stay down. The journals are kept in $CHECK_LOGS (default: a new temporary directory).
set -euo pipefail
cd "$(dirname "$0")/../.."
image=ppo-systemd-check
logs=${CHECK_LOGS:-$(mktemp -d)}
mkdir -p "$logs"
name=
source deploy/check-common.sh

x() { docker exec "$name" "$@"; }

# await PATTERN UNIT...: blocks until the units' journal has a line matching PATTERN.
await() {
    local pattern=$1 units=""
    shift
    for unit in "$@"; do units="$units -u '$unit'"; done
    timeout 300 docker exec "$name" sh -c \
        "journalctl -f -n all -o cat $units | grep -m1 -qE '$pattern'" ||
        fail "no journal line matching '$pattern' within 300 s"
}

# unit_state UNIT: "ActiveState=… ExecMainStatus=… InvocationID=…" (a restart is a new
# invocation).
unit_state() {
    x systemctl show -p ActiveState -p ExecMainStatus -p InvocationID "$1" | sort | paste -sd' '
}

# start_machine NAME [docker run flags]: a container of the check image with systemd up.
start_machine() {
    name=$1
    left_up="the container $name (docker exec -it $name journalctl)"
    shift
    docker rm -f "$name" >/dev/null 2>&1 || true
    docker run -d --name "$name" --cap-add SYS_ADMIN --security-opt seccomp=unconfined \
        --cgroupns=host -v /sys/fs/cgroup:/sys/fs/cgroup:rw --tmpfs /run --tmpfs /run/lock \
        --shm-size 1g "$@" "$image" >/dev/null
    # systemd's bus comes up a moment after the container starts; nothing announces it outside.
    local deadline=$((SECONDS + 30))
    until x systemctl is-system-running --wait >/dev/null 2>&1; do
        ((SECONDS < deadline)) || fail "systemd did not come up: $(x systemctl is-system-running 2>&1)"
        sleep 0.5
    done
}

# stays_down UNIT...: each unit ends (within 60 s), exited 0, and is not started again.
stays_down() {
    local unit deadline before="" after=""
    for unit in "$@"; do
        deadline=$((SECONDS + 60))
        while [ "$(x systemctl is-active "$unit" || true)" != inactive ]; do
            ((SECONDS < deadline)) || fail "$unit still $(unit_state "$unit") 60 s after the run ended"
            sleep 1
        done
    done
    for unit in "$@"; do before="$before$(unit_state "$unit") / "; done
    sleep 5 # longer than RestartSec: a restart would have happened by now
    for unit in "$@"; do after="$after$(unit_state "$unit") / "; done
    [ "$before" = "$after" ] || fail "the actors changed after the run: $before -> $after"
    for unit in "$@"; do
        grep -qE '^ActiveState=inactive ExecMainStatus=0 ' <<<"$(unit_state "$unit")" ||
            fail "$unit did not exit 0 after the run: $(unit_state "$unit")"
    done
    echo "  the actors exited 0 after the run and stay down ($after)"
}

# finished SUMMARY: the run's last line says 977 iterations, not interrupted.
finished() {
    grep -q '"iterations":977,' <<<"$1" || fail "run ended early: $1"
    grep -q '"interrupted":false' <<<"$1" || fail "run interrupted: $1"
    echo "  run finished: 977 iterations"
}

check_local() {
    start_machine ppo-systemd-check
    x systemctl enable --now learner.service actor@0.service actor@1.service 2>/dev/null
    echo "systemd: learner.service, actor@0, actor@1"
    local units=(learner 'actor@*')

    await '"message":"iteration","iteration":100,' "${units[@]}"
    echo "  killing actor@1 at iteration 100"
    x systemctl kill -s KILL actor@1
    await '"message":"actor admitted","actor":1,"pid":[0-9]+,"incarnation":1' "${units[@]}"
    echo "  actor@1 restarted and admitted as incarnation 1"

    await '"message":"iteration","iteration":300,' "${units[@]}"
    echo "  killing the learner at iteration 300"
    x systemctl kill -s KILL learner
    await '"message":"resuming from the checkpoint"' "${units[@]}"
    await '"message":"continuing the episode in progress from the snapshot","actor":1' "${units[@]}"
    echo "  the learner restarted and resumed; the actors rejoined and continued their episodes"

    await '"message":"run finished"' "${units[@]}"
    finished "$(x journalctl -o cat -u learner | grep '"message":"run finished"' | tail -1)"
    stays_down actor@0 actor@1
    x journalctl -o cat --no-pager >"$logs/systemd-local.log"
    echo "  journal: $logs/systemd-local.log"
    docker rm -f "$name" >/dev/null
    name=
    left_up=
}

check_remote() {
    local network=ppo-systemd-check-net learner=ppo-systemd-check-learner
    docker rm -f "$learner" >/dev/null 2>&1 || true
    docker network rm "$network" >/dev/null 2>&1 || true
    docker network create "$network" >/dev/null
    # The learner host: as remote-actor@.service's notes give its command (it creates the key).
    docker run -d --name "$learner" --network "$network" --shm-size 1g --entrypoint learner \
        ppo-shm:latest --actors 2 --remote-actors 1 --listen tcp/0.0.0.0:7447 \
        --key-file /home/ppo/run.key --run-id ppo-main --log-json >/dev/null
    await_log "$learner" '"message":"listening for remote actors"'

    # The actor host, installed as the unit's notes say: the key (owner ppo, mode 0600) and
    # /etc/ppo/remote.env.
    start_machine ppo-systemd-check-actor-host --network "$network"
    x mkdir -p /etc/ppo
    docker cp "$learner:/home/ppo/run.key" - | docker cp - "$name:/etc/ppo/"
    x chown ppo:ppo /etc/ppo/run.key
    x chmod 600 /etc/ppo/run.key
    x sh -c "echo PPO_LEARNER=tcp/$learner:7447 > /etc/ppo/remote.env"
    left_up="$left_up and the learner's container $learner"
    x systemctl enable --now remote-actor@1.service 2>/dev/null
    echo "systemd: remote-actor@1 on an actor host; the learner on another container"

    await_log "$learner" '"message":"actor admitted","actor":1,"pid":[0-9]+,"incarnation":0'
    await_log "$learner" '"message":"iteration","iteration":100,'
    echo "  killing remote-actor@1 at iteration 100"
    x systemctl kill -s KILL remote-actor@1
    await_log "$learner" '"message":"actor admitted","actor":1,"pid":[0-9]+,"incarnation":1'
    echo "  remote-actor@1 restarted and admitted as incarnation 1"

    local code
    code=$(timeout 300 docker wait "$learner") || fail "the learner did not finish within 300 s"
    [ "$code" -eq 0 ] || fail "the learner exited $code"
    finished "$(docker logs "$learner" 2>&1 | grep '"message":"run finished"' | tail -1)"
    local batches
    batches=$(remote_batches "$learner") # set -e: a failure there ends the check
    echo "  $batches batches came over TCP"
    stays_down remote-actor@1
    x journalctl -o cat --no-pager >"$logs/systemd-remote-actor-host.log"
    docker logs "$learner" >"$logs/systemd-remote-learner.log" 2>&1
    echo "  logs: $logs/systemd-remote-*.log"
    docker rm -f "$name" "$learner" >/dev/null
    name=
    left_up=
    docker network rm "$network" >/dev/null
}

docker build -q -t ppo-shm:latest -f deploy/Dockerfile . >/dev/null
docker build -q -t "$image" -f deploy/systemd/check.Dockerfile deploy/systemd >/dev/null
run_checks "$@"
