# Builds the learner, learner-tools and actor binaries; one image serves both roles (see compose.yaml).
FROM rust:1.95-bookworm AS build
WORKDIR /src
# The dependencies first, in a layer of their own, built against empty stand-ins of the
# workspace's crates: editing the sources reuses it and recompiles only the workspace (about a
# minute on 2 cores instead of eight). It is rebuilt when a manifest or the lock file changes.
COPY Cargo.toml Cargo.lock ./
COPY protocol/Cargo.toml protocol/
COPY rng/Cargo.toml rng/
COPY model/Cargo.toml model/
COPY envs/Cargo.toml envs/
COPY remote/Cargo.toml remote/
COPY actor/Cargo.toml actor/
COPY learner/Cargo.toml learner/
COPY learner-tools/Cargo.toml learner-tools/
COPY tests/Cargo.toml tests/
RUN for crate in protocol rng model envs remote actor learner learner-tools tests; do \
        mkdir -p "$crate/src" && : > "$crate/src/lib.rs"; \
    done \
    && for binary in actor learner learner-tools; do echo 'fn main() {}' > "$binary/src/main.rs"; done \
    && cargo build --release --bins \
    && rm -rf protocol rng model envs remote actor learner learner-tools tests
COPY . .
# COPY keeps the sources' modification times, which can be older than the stand-ins' build:
# touched, cargo sees every workspace crate as changed.
RUN find protocol rng model envs remote actor learner learner-tools tests -name '*.rs' -exec touch {} + \
    && cargo build --release --bins

FROM debian:bookworm-slim
# The run directories and iceoryx2's registry exist in the image, owned by the user the containers
# run as: a named volume mounted on them starts with their owner (a directory the image lacks
# would be created root's, and the learner refused its run directory).
RUN useradd --create-home --uid 1000 ppo \
    && mkdir -p /home/ppo/runs /tmp/iceoryx2 \
    && chown ppo:ppo /home/ppo/runs /tmp/iceoryx2
COPY --from=build /src/target/release/learner /src/target/release/learner-tools /src/target/release/actor /usr/local/bin/
USER ppo
WORKDIR /home/ppo
ENTRYPOINT ["learner"]
