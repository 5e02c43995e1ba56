# docker compose -f deploy/compose/compose.yaml up --build
# Learner and actors share the host's IPC namespace, so iceoryx2's /dev/shm segments are
# visible to all of them; every container runs as the same uid.
x-common: &common
  image: ppo-shm:latest
  ipc: host
  shm_size: "1gb"
  user: "1000:1000"
  environment:
    RUST_LOG: info
  volumes:
    - ppo-runs:/home/ppo/runs
    # iceoryx2 keeps its node and service registry here; all containers must see the same one.
    # A named volume, not the host's /tmp/iceoryx2: it starts owned by the image's user (a host
    # directory docker creates is root's, and no node could be created in it).
    - iceoryx2:/tmp/iceoryx2

services:
  learner:
    <<: *common
    build:
      context: ../..
      dockerfile: deploy/Dockerfile
    entrypoint: ["learner"]
    # --auto-resume: a restarted container continues the run from its last checkpoint.
    command: ["--external", "--actors", "2", "--run-id", "ppo-main", "--run-dir", "/home/ppo/runs/ppo-main", "--auto-resume", "--log-json"]
    stop_signal: SIGTERM
    stop_grace_period: 60s
    restart: on-failure

  actor-0:
    <<: *common
    entrypoint: ["actor"]
    command: ["--run-id", "ppo-main", "--actor-id", "0", "--env", "pendulum-swingup", "--connect-timeout-s", "120", "--log-json"]
    depends_on: [learner]
    # An actor whose learner went before the run's end exits 75 and is started again; when the
    # run is over it exits 0 and stays down.
    restart: on-failure

  actor-1:
    <<: *common
    entrypoint: ["actor"]
    command: ["--run-id", "ppo-main", "--actor-id", "1", "--env", "pendulum-swingup", "--connect-timeout-s", "120", "--log-json"]
    depends_on: [learner]
    restart: on-failure

volumes:
  ppo-runs:
  iceoryx2:
