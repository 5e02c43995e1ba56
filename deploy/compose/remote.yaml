# docker compose -f deploy/compose/remote.yaml up --build
#
# Two hosts on one machine: the learner host (the learner and the actor it spawns, id 0, in one
# container and one IPC namespace) and an actor host (actor 1, an IPC namespace of its own, no
# /dev/shm in common with the learner). They reach each other only over the `wan` network, by
# TCP: the remote actor joins with --connect over zenoh, authenticated with the run's key.
#
# The key: both containers read the same secret file, which must be readable by its owner only
# (uid 1000, mode 0600); create it once with
#   (umask 077; head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > deploy/compose/ppo.key)
# On real separate hosts, copy that file to each actor host and give --connect the learner's
# address.
x-common: &common
  image: ppo-shm:latest
  shm_size: "1gb"
  user: "1000:1000"
  environment:
    RUST_LOG: info
  secrets: [ppo_key]
  networks: [wan]

services:
  learner:
    <<: *common
    build:
      context: ../..
      dockerfile: deploy/Dockerfile
    # The learner's IPC namespace is its own; its local actor is its child, in the same one.
    ipc: private
    entrypoint: ["learner"]
    command: ["--actors", "2", "--remote-actors", "1", "--listen", "tcp/0.0.0.0:7447",
              "--key-file", "/run/secrets/ppo_key", "--run-id", "ppo-main",
              "--run-dir", "/home/ppo/runs/ppo-main", "--auto-resume", "--log-json"]
    volumes:
      - ppo-runs:/home/ppo/runs
    stop_signal: SIGTERM
    stop_grace_period: 60s
    restart: on-failure

  actor-host-1:
    <<: *common
    ipc: private
    entrypoint: ["actor"]
    # A learner restart is rejoined by the same process; a lost one (120 s) ends it (exit 75),
    # and `restart: on-failure` starts it again; when the run is over it exits 0 and stays down.
    command: ["--run-id", "ppo-main", "--actor-id", "1", "--env", "pendulum-swingup",
              "--connect", "tcp/learner:7447", "--key-file", "/run/secrets/ppo_key",
              "--connect-timeout-s", "120", "--log-json"]
    depends_on: [learner]
    restart: on-failure

networks:
  wan: {}

secrets:
  ppo_key:
    file: ./ppo.key

volumes:
  ppo-runs:
