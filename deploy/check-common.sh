# What deploy/compose/check.sh and deploy/systemd/check.sh share; sourced, not run. Each defines
# check_local and check_remote, and sets left_up to what a failure leaves running.
left_up=

fail() {
    echo "check FAILED: $*" >&2
    [ -z "$left_up" ] || echo "left up to inspect: $left_up" >&2
    exit 1
}

# await_log CONTAINER PATTERN: blocks until the container's log has a line matching PATTERN. The
# log is followed while the container runs; while docker restarts it, looked at each second.
await_log() {
    local deadline=$((SECONDS + 300))
    until timeout $((deadline - SECONDS + 1)) sh -c "docker logs -f '$1' 2>&1 | grep -m1 -qE '$2'"; do
        ((SECONDS < deadline)) ||
            fail "no log line matching '$2' in $(docker inspect -f '{{.Name}}' "$1") within 300 s"
        sleep 1
    done
}

# remote_batches CONTAINER: the batches its learner received over the network (its last count,
# logged when the learner closes); fails when none came.
remote_batches() {
    local batches
    batches=$(docker logs "$1" 2>&1 | grep 'batches received over the network' | tail -1 |
        grep -oE '"batches":[0-9]+' | cut -d: -f2)
    [ "${batches:-0}" -gt 0 ] || fail "no batch came over the network"
    echo "$batches"
}

# run_checks [local|remote|all]
run_checks() {
    case "${1:-all}" in
    local) check_local ;;
    remote) check_remote ;;
    all)
        check_local
        check_remote
        ;;
    *) fail "unknown set-up '$1' (local, remote or nothing for both)" ;;
    esac
    echo "check passed"
}
