# A machine for deploy/systemd/check.sh (built with deploy/systemd as its context): systemd as
# PID 1, with the units installed as their notes say (the units, the user `ppo`, the binaries
# in /opt/ppo/bin).
FROM ppo-shm:latest AS binaries

FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends systemd systemd-sysv \
    && rm -rf /var/lib/apt/lists/*
RUN useradd --system ppo
COPY learner.service actor@.service remote-actor@.service /etc/systemd/system/
COPY --from=binaries /usr/local/bin/learner /usr/local/bin/learner-tools /usr/local/bin/actor /opt/ppo/bin/
STOPSIGNAL SIGRTMIN+3
CMD ["/lib/systemd/systemd"]
