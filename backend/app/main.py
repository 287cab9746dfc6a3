"""The FastAPI app: `create_app(settings)`; the lifespan prepares the database (migrations,
runs a crash left open marked aborted), starts the hardware worker and the live fan-out, and
on shutdown stores the active run, zeroes the outputs and stops the worker."""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import logging
import threading
from collections.abc import AsyncIterator, Awaitable, Callable
from importlib.resources import files
from pathlib import Path

import plotly
from fastapi import Depends, FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.engine import Engine
from sqlmodel import Session
from starlette.concurrency import run_in_threadpool

from backend import shipped_dir
from backend.app.auth import ControlLease, load_or_create_token
from backend.app.body_limit import MB, BodyLimit
from backend.app.commissioning.service import Commissionings
from backend.app.deps import refuse_while_reserved
from backend.app.errors import ERROR_RESPONSES, install_error_handlers
from backend.app.identify import Identifications
from backend.app.jobs import Jobs
from backend.app.lab import Lab
from backend.app.live import LiveFanout
from backend.app.routes import (
    benchmark,  # POST /api/benchmark
    commissioning,  # POST /api/commissioning
    controller,
    design,
    estop,
    health,
    home,  # POST /api/home
    identifications,
    imports,
    jobs,
    lease,
    live,
    models,
    plant,
    presets,
    runs,
    twin,  # PUT/GET /api/twin
)
from backend.app.settings import Settings
from backend.storage.commissionings import mark_unfinished_commissionings_failed
from backend.storage.database import create_db_engine, redact_url
from backend.storage.errors import DatabaseUnavailable
from backend.storage.identifications import mark_unfinished_identifications_failed
from backend.storage.migrate import upgrade_to_head
from backend.storage.runs import mark_unfinished_runs_aborted
from backend.worker import HardwareWorker, WorkerStartupError

log = logging.getLogger(__name__)

FRONTEND_DIR = shipped_dir("frontend")
PLOTLY_JS = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
DOCS_ASSETS = files("fastapi_offline") / "static"
"""Swagger UI's and ReDoc's files, from the installed `fastapi-offline` (no CDN)."""
DOCS_ASSETS_URL = "/static/vendor/docs"
ROUTERS = (
    health,
    controller,
    imports,
    runs,
    estop,
    presets,
    lease,
    live,
    identifications,
    models,
    plant,
    design,
    jobs,
    home,
    benchmark,
    twin,
    commissioning,
)
STARTUP_ERRORS = (DatabaseUnavailable, WorkerStartupError, OSError)
ANALYSIS_MODULES = ("backend.design.frequency",)
"""The loop analysis (python-control, scipy.signal: seconds of CPU to import), loaded in the
background once the app serves: /api/health does not wait for it, a pre-flight seldom does."""


def import_in_background(names: tuple[str, ...]) -> threading.Thread:
    """Import the modules `names` in a daemon thread (started; returned)."""
    thread = threading.Thread(
        target=lambda: [importlib.import_module(name) for name in names],
        name="analysis-imports",
        daemon=True,
    )
    thread.start()
    return thread


"""Configuration problems the lifespan reports as `app.state.startup_error` (one line)."""


def prepare_database(url: str) -> Engine:
    """Engine, schema at the newest migration, runs a crash left `running` marked aborted."""
    engine = create_db_engine(url)
    upgrade_to_head(url)
    aborted = mark_unfinished_runs_aborted(engine)
    with Session(engine) as session:
        failed = mark_unfinished_identifications_failed(session)
        unfinished = mark_unfinished_commissionings_failed(session)
    if unfinished:
        log.warning("commissionings %s were left running by a crash: marked failed", unfinished)
    if failed:
        log.warning("identifications %s were left unfinished by a crash: marked failed", failed)
    if aborted:
        log.warning("runs %s were left running by a crash: marked aborted", aborted)
    return engine


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        try:
            engine = await run_in_threadpool(prepare_database, settings.database_url)
            token = load_or_create_token(settings.operator_token, settings.data_dir)
            app.state.operator_token = token
            worker = HardwareWorker(settings.worker_config())
            await run_in_threadpool(worker.start)
        except STARTUP_ERRORS as exc:
            app.state.startup_error = str(exc)  # `flexlab serve` shows it as one line
            raise
        lab = Lab(
            worker,
            engine,
            ControlLease(settings.lease_ttl_s),
            payload_g=settings.payload_g,
            simulated=settings.simulated,
            home_timeout_s=settings.home_timeout_s,
        )
        app.state.lab = lab
        app.state.jobs = Jobs(scheduler=settings.dask_scheduler or "")
        app.state.identifications = Identifications(
            lab, app.state.jobs, settings.identification_min_fit_percent
        )
        app.state.commissionings = Commissionings(lab, app.state.identifications, engine)
        try:
            await run_in_threadpool(lab.start)  # the start-up twin follows in a thread
            app.state.fanout = LiveFanout(  # stored_runs: the stored run of each worker run
                worker,
                lab.status,
                stored_runs=lambda: {r.worker_run_id: r.run_id for r in lab.persister.pending()},
            )
            fanout_task = asyncio.create_task(app.state.fanout.run(), name="live-fanout")
            import_in_background(ANALYSIS_MODULES)
            log.info(
                "flexlab on %s hardware, database %s",
                settings.hardware,
                redact_url(settings.database_url),
            )
            yield
            fanout_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await fanout_task
        finally:
            await run_in_threadpool(app.state.commissionings.shutdown)
            await run_in_threadpool(lab.shutdown)
            await run_in_threadpool(app.state.identifications.wait_idle)
            await run_in_threadpool(app.state.jobs.shutdown)
            engine.dispose()

    app = FastAPI(
        title="flexlab",
        summary="Flexible-link manipulator lab: live control, runs, presets",
        lifespan=lifespan,
        responses=ERROR_RESPONSES,
        dependencies=[Depends(refuse_while_reserved)],  # a commissioning holds the rig: 409
        docs_url=None,  # served below from local files
        redoc_url=None,
    )
    install_error_handlers(app)
    app.add_middleware(BodyLimit, max_bytes=round(settings.max_upload_mb * MB))
    app.state.benchmarks = benchmark.BenchmarkRecord()  # the newest benchmark
    for module in ROUTERS:
        app.include_router(module.router)
    add_docs(app)
    add_page_names(app)

    @app.get("/static/vendor/plotly.min.js", include_in_schema=False)
    def plotly_js() -> FileResponse:
        return FileResponse(PLOTLY_JS, media_type="text/javascript")

    app.mount("/static", StaticFiles(directory=FRONTEND_DIR, check_dir=False), name="static")
    app.mount("/", StaticFiles(directory=FRONTEND_DIR, html=True, check_dir=False), name="pages")
    return app


def add_docs(app: FastAPI) -> None:
    """`/docs` (Swagger UI) and `/redoc` as FastAPI serves them, with their files self-hosted."""
    assert app.openapi_url is not None

    @app.get("/docs", include_in_schema=False)
    def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url,
            title=f"{app.title} - Swagger UI",
            swagger_js_url=f"{DOCS_ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{DOCS_ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=f"{DOCS_ASSETS_URL}/favicon.png",
        )

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> HTMLResponse:
        return get_redoc_html(
            openapi_url=app.openapi_url,
            title=f"{app.title} - ReDoc",
            redoc_js_url=f"{DOCS_ASSETS_URL}/redoc.standalone.js",
            redoc_favicon_url=f"{DOCS_ASSETS_URL}/favicon.png",
            with_google_fonts=False,
        )

    app.mount(DOCS_ASSETS_URL, StaticFiles(directory=DOCS_ASSETS), name="docs-assets")


def add_page_names(app: FastAPI) -> None:
    """Each page also under its name alone: `/runs` serves runs.html as `/runs.html` does."""
    for page in sorted(FRONTEND_DIR.glob("*.html")):
        app.add_route(f"/{page.stem}", page_endpoint(page), include_in_schema=False)


def page_endpoint(page: Path) -> Callable[[Request], Awaitable[FileResponse]]:
    async def serve(request: Request) -> FileResponse:
        return FileResponse(page)

    return serve
