# flexlab: the web application (REST, WebSocket, dashboard) on the simulator by default.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    FLEXLAB_HOST=0.0.0.0 FLEXLAB_PORT=8000 \
    FLEXLAB_DATA_DIR=/data FLEXLAB_DATABASE_URL=sqlite:////data/flexlab.db
# A regular install, as tests/test_packaging.py checks it: the wheel built from these files
# carries the frontend and the migrations inside the package; the sources are then removed.
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY backend backend
COPY hardware hardware
COPY migrations migrations
COPY frontend frontend
RUN pip install . && rm -rf /src
WORKDIR /data
VOLUME /data
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=60s --retries=3 \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"
# flexlab serve applies the migrations (alembic upgrade head) before uvicorn starts serving.
CMD ["flexlab", "serve"]
