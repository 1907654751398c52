# Build: a release binary; run: a slim image as a non-root user.
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock build.rs ./
COPY src src
COPY migrations migrations
COPY assets assets
COPY web web
COPY benches benches
COPY tests tests
COPY openapi.yaml README.md ./
RUN cargo build --release --locked --bin ctaflow

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin ctaflow \
    && mkdir -p /data && chown ctaflow:ctaflow /data
COPY --from=build /src/target/release/ctaflow /usr/local/bin/ctaflow
USER ctaflow
VOLUME ["/data"]
ENV CTAFLOW_DATA_DIR=/data \
    CTAFLOW_LISTEN=0.0.0.0:8080 \
    CTAFLOW_LOG_FORMAT=json
EXPOSE 8080
# Listening beyond loopback needs tokens: pass CTAFLOW_API_TOKENS or mount
# a file and set CTAFLOW_API_TOKENS_FILE.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
    CMD ["ctaflow", "healthcheck", "--url", "http://127.0.0.1:8080/healthz"]
ENTRYPOINT ["ctaflow"]
CMD ["serve"]
