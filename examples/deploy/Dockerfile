# The server binary on a slim Debian (the same base the CI machines use).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p swarmgear-server

FROM debian:bookworm-slim
COPY --from=build /src/target/release/swarmgear-server /usr/local/bin/swarmgear-server
USER 65534
ENTRYPOINT ["/usr/local/bin/swarmgear-server"]
