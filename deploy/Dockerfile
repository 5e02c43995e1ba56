# Builds the learner and actor binaries; one image serves both roles (see compose.yaml).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --bins

FROM debian:bookworm-slim
# The run directories and iceoryx2's registry exist in the image, owned by the user the containers
# run as: a named volume mounted on them starts with their owner (a directory the image lacks
# would be created root's, and the learner refused its run directory).
RUN useradd --create-home --uid 1000 ppo \
    && mkdir -p /home/ppo/runs /tmp/iceoryx2 \
    && chown ppo:ppo /home/ppo/runs /tmp/iceoryx2
COPY --from=build /src/target/release/learner /src/target/release/actor /usr/local/bin/
USER ppo
WORKDIR /home/ppo
ENTRYPOINT ["learner"]
