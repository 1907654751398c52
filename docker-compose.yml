# PostgreSQL and two ctaflow nodes sharing one queue, one store and one
# data volume (README, "Several servers"). Tokens are required beyond
# loopback: CTAFLOW_API_TOKENS=change-me docker compose up
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: ctaflow
      POSTGRES_PASSWORD: ctaflow
      POSTGRES_DB: ctaflow
      POSTGRES_INITDB_ARGS: --locale=C --encoding=UTF8
    volumes:
      - db:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "ctaflow"]
      interval: 5s
      retries: 10

  node1: &node
    build: .
    depends_on:
      db:
        condition: service_healthy
    environment:
      CTAFLOW_DATABASE_URL: postgres://ctaflow:ctaflow@db/ctaflow
      CTAFLOW_API_TOKENS: ${CTAFLOW_API_TOKENS:?set CTAFLOW_API_TOKENS}
    volumes:
      - data:/data
    ports:
      - "8080:8080"

  node2:
    <<: *node
    ports:
      - "8081:8080"

volumes:
  db:
  data:
