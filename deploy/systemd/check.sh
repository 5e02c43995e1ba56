#!/usr/bin/env bash
# Runs learner.service and actor@.service under a real systemd (a container with systemd as
# PID 1, deploy/systemd/check.Dockerfile), installed as their notes say, with the faults the
# README says they survive: actor@1 SIGKILLed mid-run (Restart=on-failure brings it back as the
# id's next incarnation), then the learner SIGKILLed (restarted after RestartSec, --auto-resume
# continues from its checkpoint, the actors exit 75, are restarted and continue their episodes).
# The run must finish its 977 iterations uninterrupted; then the actors must exit 0 and stay
# down. Needs a Linux Docker host (run on a cgroup v1 one); not part of CI (no Docker engine);
# about a minute after the images are built. The journal is kept in $CHECK_LOGS (default: a new
# temporary directory).
set -euo pipefail
cd "$(dirname "$0")/../.."
name=ppo-systemd-check
logs=${CHECK_LOGS:-$(mktemp -d)}

fail() {
    echo "check FAILED: $*" >&2
    echo "the container $name is left up to inspect (docker exec -it $name journalctl)" >&2
    exit 1
}

x() { docker exec "$name" "$@"; }

# await PATTERN: blocks until the units' journal has a line matching PATTERN.
await() {
    timeout 300 docker exec "$name" sh -c \
        "journalctl -f -n all -o cat -u learner -u 'actor@*' | grep -m1 -qE '$1'" ||
        fail "no journal line matching '$1' within 300 s"
}

# unit_state UNIT: "ActiveState=… ExecMainStatus=… InvocationID=…" (a restart is a new
# invocation).
unit_state() {
    x systemctl show -p ActiveState -p ExecMainStatus -p InvocationID "$1" | sort | paste -sd' '
}

docker build -q -t ppo-shm:latest -f deploy/Dockerfile . >/dev/null
docker build -q -t "$name" -f deploy/systemd/check.Dockerfile deploy/systemd >/dev/null
docker rm -f "$name" >/dev/null 2>&1 || true
docker run -d --name "$name" --cap-add SYS_ADMIN --security-opt seccomp=unconfined \
    --cgroupns=host -v /sys/fs/cgroup:/sys/fs/cgroup:rw --tmpfs /run --tmpfs /run/lock \
    --shm-size 1g "$name" >/dev/null
# systemd's bus comes up a moment after the container starts; nothing announces it outside.
deadline=$((SECONDS + 30))
until x systemctl is-system-running --wait >/dev/null 2>&1; do
    ((SECONDS < deadline)) || fail "systemd did not come up: $(x systemctl is-system-running 2>&1)"
    sleep 0.5
done
x systemctl enable --now learner.service actor@0.service actor@1.service 2>/dev/null
echo "systemd: learner.service, actor@0, actor@1"

await '"message":"iteration","iteration":100,'
echo "  killing actor@1 at iteration 100"
x systemctl kill -s KILL actor@1
await '"message":"actor admitted","actor":1,"pid":[0-9]+,"incarnation":1'
echo "  actor@1 restarted and admitted as incarnation 1"

await '"message":"iteration","iteration":300,'
echo "  killing the learner at iteration 300"
x systemctl kill -s KILL learner
await '"message":"resuming from the checkpoint"'
await '"message":"continuing the episode in progress from the snapshot","actor":1'
echo "  the learner restarted and resumed; the actors rejoined and continued their episodes"

await '"message":"run finished"'
summary=$(x journalctl -o cat -u learner | grep '"message":"run finished"' | tail -1)
grep -q '"iterations":977,' <<<"$summary" || fail "run ended early: $summary"
grep -q '"interrupted":false' <<<"$summary" || fail "run interrupted: $summary"
echo "  run finished: 977 iterations"

for unit in actor@0 actor@1; do
    deadline=$((SECONDS + 60))
    while [ "$(x systemctl is-active "$unit" || true)" != inactive ]; do
        ((SECONDS < deadline)) || fail "$unit still $(unit_state $unit) 60 s after the run ended"
        sleep 1
    done
done
before="$(unit_state actor@0) / $(unit_state actor@1)"
sleep 5 # longer than RestartSec: a restart would have happened by now
after="$(unit_state actor@0) / $(unit_state actor@1)"
[ "$before" = "$after" ] || fail "the actors changed after the run: $before -> $after"
grep -qE '^ActiveState=inactive ExecMainStatus=0 .* / ActiveState=inactive ExecMainStatus=0 ' \
    <<<"$after" || fail "the actors did not exit 0 after the run: $after"
echo "  the actors exited 0 after the run and stay down ($after)"

x journalctl -o cat --no-pager >"$logs/systemd.log"
echo "  journal: $logs/systemd.log"
docker rm -f "$name" >/dev/null
echo "check passed"
