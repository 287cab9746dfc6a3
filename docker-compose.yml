# docker compose up                      -> the app on the simulator, SQLite in the volume
# docker compose --profile postgres up   -> with PostgreSQL: set
#   FLEXLAB_DATABASE_URL=postgresql://flexlab:flexlab@postgres/flexlab
# The real DAS-1600 (FLEXLAB_HARDWARE=das1600) needs the port device and raw I/O:
#   devices: ["/dev/port:/dev/port"]   and   cap_add: [SYS_RAWIO]
# (or `docker run --device /dev/port --cap-add SYS_RAWIO ...`); Secure Boot / kernel
# lockdown refuses /dev/port whatever the container may do.
services:
  app:
    build: .
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      FLEXLAB_HARDWARE: ${FLEXLAB_HARDWARE:-sim}
      FLEXLAB_DATABASE_URL: ${FLEXLAB_DATABASE_URL:-sqlite:////data/flexlab.db}
      FLEXLAB_OPERATOR_TOKEN: "${FLEXLAB_OPERATOR_TOKEN:?set FLEXLAB_OPERATOR_TOKEN (8+ characters), the container listens beyond loopback}"
    volumes:
      - flexlab-data:/data
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"
      interval: 15s
      timeout: 5s
      start_period: 60s
      retries: 3
    restart: unless-stopped

  postgres:
    image: postgres:16
    profiles: [postgres]
    environment:
      POSTGRES_USER: flexlab
      POSTGRES_PASSWORD: flexlab
      POSTGRES_DB: flexlab
    volumes:
      - flexlab-postgres:/var/lib/postgresql/data
    healthcheck:
      test: [CMD-SHELL, "pg_isready -U flexlab -d flexlab"]
      interval: 5s
      timeout: 5s
      retries: 10

volumes:
  flexlab-data:
  flexlab-postgres:
