"""The FastAPI application: ``create_app()`` wires settings, storage, queue, routes and errors.

Run it with ``uvicorn --factory service.app:create_app`` (``make up`` does).
"""
import asyncio
import gc
import logging
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from redis.exceptions import RedisError
from starlette.concurrency import run_in_threadpool
from fastapi.staticfiles import StaticFiles

from jobstore.queue import JobQueue
from jobstore.settings import Settings, get_settings
from jobstore.storage import StorageUnavailable
from jobstore.backends import open_storage
from service.errors import documented_errors, install_error_handlers
from service.jobs import Jobs
from service.routes import events, examples, health, jobs, results, views
from service.uploads import UploadGate

DEFAULT_STATIC = Path(__file__).parent / "static"
# staging folders older than this at start-up were left by an API that died mid-upload
STALE_UPLOAD_S = 3600.0
# `npm ci` installs three.js here (package.json); the Dockerfile copies it to the same place in the image
DEFAULT_THREE = Path(__file__).resolve().parents[1] / "node_modules" / "three"

DESCRIPTION = """Contact-preserving shape transfer (Basset et al., MIG 2019) as a job service.

Upload the source rest and posed meshes, the target rest mesh and the segmentation; the transfer runs on an
RQ worker; follow its progress and energies, then download the result as GLB, OBJ or PLY.
Every 4xx answer is an `ErrorResponse` naming the field at fault and the reason."""


def create_app(settings: Settings | None = None) -> FastAPI:
    """A ready application for ``settings`` (default: from the environment)."""
    settings = settings or get_settings()
    app = FastAPI(title="shape-transfer", version="1.0.0", description=DESCRIPTION, lifespan=maintenance)
    storage = open_storage(settings)
    storage.sweep_incoming(STALE_UPLOAD_S)
    storage.ensure_ready()
    app.state.settings = settings
    app.state.jobs = Jobs(settings, storage, JobQueue(settings))
    install_error_handlers(app)
    app.add_middleware(UploadGate, settings=settings)  # uploads in flight capped per client and in all
    for module in (health, examples, jobs, events, results, views):
        app.include_router(module.router)
    mount_vendor(app, settings.three_dir or DEFAULT_THREE)  # before "/": the page's mount would catch it
    mount_static(app, settings.static_dir or DEFAULT_STATIC)
    install_openapi(app, keyed=bool(settings.api_keys))
    return app


@asynccontextmanager
async def maintenance(app: FastAPI):
    """While the app serves: the job list's index rebuilt if Redis does not have it (first start, a Redis
    that lost its data), then the retention sweep every retention_sweep_interval_s. Both run here, in the
    API, not in a worker: the API owns the job folders' life (it creates and purges them and keeps the
    index), and it sweeps whether or not a worker runs. Several APIs on one storage folder each sweep;
    removing a job twice is harmless. First, the heap of the start-up out of the collector's way (settle_heap)."""
    settle_heap()
    task = asyncio.create_task(_maintain(app.state.jobs))
    yield
    task.cancel()


def settle_heap() -> None:
    """Whatever is alive once the app starts (the modules of the solver and the web stack, about 190,000 objects,
    there for the life of the process) frozen out of the garbage collector's full collections: each scanned them
    all, 0.1-0.2 s with the event loop stopped, and a burst of requests (2,000 stalled uploads) set one off
    every thousand or so. The garbage of the start-up is collected first."""
    gc.collect()
    gc.freeze()


async def _maintain(jobs: Jobs) -> None:
    log = logging.getLogger("shape_transfer.retention")
    try:
        await run_in_threadpool(jobs.index.ensure, jobs.storage)
    except (RedisError, StorageUnavailable) as exc:  # GET /v1/jobs rebuilds it once both answer; the sweeps go on
        log.warning("job index not rebuilt at start-up: %s", exc)
    while True:
        try:
            removed = await run_in_threadpool(jobs.sweep)
        except Exception:  # a full disk, a permission: logged, and the next sweep tries again
            log.exception("retention sweep failed")
        else:
            if removed:
                log.info("retention: removed %d job(s) ended over %g h ago", len(removed),
                         jobs.settings.retention_hours)
        await asyncio.sleep(jobs.settings.retention_sweep_interval_s)


def install_openapi(app: FastAPI, keyed: bool) -> None:
    """The served schema: every 422 documented as the ErrorResponse it is (service.errors.documented_errors)
    and, without API keys, no security declared (nothing asks for one then; the committed document,
    service.openapi, describes a deployment with keys)."""
    generated = app.openapi

    def schema() -> dict:
        if app.openapi_schema is None:
            doc = documented_errors(generated())
            if not keyed:
                for operations in doc["paths"].values():
                    for operation in operations.values():
                        operation.pop("security", None)
                doc.get("components", {}).pop("securitySchemes", None)
            app.openapi_schema = doc
        return app.openapi_schema
    app.openapi = schema


def mount_vendor(app: FastAPI, three: Path) -> None:
    """Serve the installed three.js package at /vendor/three (the page's import map points there), so the
    page works offline: no CDN. Only build/ and examples/jsm/ are reachable (what the page imports)."""
    for sub, url in (("build", "/vendor/three/build"), ("examples/jsm", "/vendor/three/examples/jsm")):
        if (Path(three) / sub).is_dir():
            app.mount(url, StaticFiles(directory=Path(three) / sub), name=f"three-{sub.replace('/', '-')}")


def mount_static(app: FastAPI, folder: Path) -> None:
    """Serve ``folder`` (the studio web page) at / when it exists; API routes keep precedence."""
    if Path(folder).is_dir():
        app.mount("/", StaticFiles(directory=folder, html=True), name="static")
