# Builds the learner and actor binaries; one image serves both roles (see compose.yaml).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --bins

FROM debian:bookworm-slim
RUN useradd --create-home --uid 1000 ppo
COPY --from=build /src/target/release/learner /src/target/release/actor /usr/local/bin/
USER ppo
WORKDIR /home/ppo
ENTRYPOINT ["learner"]
