# flexlab: the web application (REST, WebSocket, dashboard) on the simulator by default.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    FLEXLAB_HOST=0.0.0.0 FLEXLAB_PORT=8000 \
    FLEXLAB_DATA_DIR=/data FLEXLAB_DATABASE_URL=sqlite:////data/flexlab.db
WORKDIR /app
COPY pyproject.toml README.md ./
COPY backend backend
COPY hardware hardware
COPY migrations migrations
COPY frontend frontend
RUN pip install .
VOLUME /data
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=60s --retries=3 \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"
# flexlab serve applies the migrations (alembic upgrade head) before uvicorn starts serving.
CMD ["flexlab", "serve"]
