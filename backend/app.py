"""The backend application: API routers, the recorder and the console's static files."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse

from backend import (
    accounts,
    assessments,
    assist,
    audit,
    auth,
    characterization,
    device,
    knee_view,
    limits,
    live,
    live_controls,
    patients,
    progress,
    schedule_torque,
    schedules,
    sessions,
    viser_proxy,
)
from backend.audit_anchor import attach_anchor
from backend.compaction import Compactor
from backend.context import CareUser, Services, now_clock
from backend.controller_session import resumable_session
from backend.controller_watch import ControllerWatch
from backend.db import Store
from backend.device_link import DeviceLink
from backend.errors_out import ERROR_RESPONSES
from backend.export import router as export_router
from backend.faults import FaultRecorder
from backend.http_guard import HttpGuard
from backend.recorder import Recorder, recover_interrupted
from backend.replies import HealthOut, ViserOut
from backend.settings import BackendSettings
from backend.telemetry_hub import TelemetryHub
from backend.throttle import LoginThrottle

#: Hooks run once the services exist (e.g. the 3D scene server); each gets the app and its services.
StartupHook = Callable[[FastAPI, Services], None]


def build_services(
    settings: BackendSettings, link: DeviceLink | None, clock: Callable[[], float] = now_clock
) -> Services:
    store = Store(settings.db_path, settings.migrations_dir)
    anchor = attach_anchor(store, settings)
    resume = resumable_session(store, link, settings.controller_timeout_s)
    recover_interrupted(store, clock(), resume)
    recorder = Recorder(store, link, clock)
    if resume is not None:
        recorder.begin(resume)  # the gap since the last commit comes back from the controller's ring
    hub = TelemetryHub(link, recorder) if link is not None else None
    throttle = LoginThrottle(settings.login_free_failures, settings.login_max_delay_s, clock)
    svc = Services(
        settings=settings,
        store=store,
        clock=clock,
        throttle=throttle,
        link=link,
        recorder=recorder,
        hub=hub,
        compactor=Compactor(store),
        anchor=anchor,
    )
    if hub is not None:
        hub.add_listener(FaultRecorder(svc))
    return svc


def create_app(
    settings: BackendSettings,
    link: DeviceLink | None = None,
    *,
    clock: Callable[[], float] = now_clock,
    pump: bool = True,
    startup_hooks: tuple[StartupHook, ...] = (),
) -> FastAPI:
    """The FastAPI app. `pump=False` leaves the telemetry pump to the caller (tests step it)."""
    svc = build_services(settings, link, clock)
    watch = ControllerWatch(svc)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if pump and svc.hub is not None:
            svc.hub.start()
            watch.start()
        if svc.compactor is not None:
            svc.compactor.requeue_unmerged()  # merges a crash or a stop interrupted
        try:
            yield
        finally:
            watch.stop()
            if svc.hub is not None:
                svc.hub.stop()
            if svc.recorder is not None and svc.recorder.session_id is not None:
                svc.recorder.flush()
            if svc.compactor is not None:
                svc.compactor.close()
            svc.store.close()

    app = FastAPI(
        title="Genu",
        version="0.1.0",
        lifespan=lifespan,
        description="Clinician therapy console for an active knee orthosis (rotary SEA).",
        docs_url="/docs" if settings.api_docs else None,
        redoc_url="/redoc" if settings.api_docs else None,
    )
    app.add_middleware(
        HttpGuard,
        openapi=lambda: app.openapi(),
        # The 3D views (viser) come through this origin (backend/viser_proxy.py).
        frame_origins=(),
        tls=settings.tls_enabled or settings.cookie_secure,
        max_body_bytes=settings.max_request_body_bytes,
    )
    app.state.services = svc

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # Field and limit only: the refused input itself may be NaN or infinity, which JSON cannot carry.
        detail = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    for router in (
        auth.router,
        accounts.router,
        audit.router,
        patients.router,
        limits.router,
        schedules.router,
        schedule_torque.router,
        sessions.router,
        progress.router,
        live_controls.router,
        export_router.router,
        device.router,
        characterization.router,
        assessments.router,
        assist.router,
        live.router,
        knee_view.router,
        viser_proxy.router,
    ):
        app.include_router(router, responses=ERROR_RESPONSES)

    @app.get("/api/viser", tags=["device"], responses=ERROR_RESPONSES)
    def viser_url(user: CareUser) -> ViserOut:
        if "knee_views" not in svc.extras:
            raise HTTPException(status_code=503, detail="3D view not running")
        return ViserOut(url=viser_proxy.LIVE_VIEW_PATH)

    @app.get("/api/health", tags=["device"])
    def health() -> HealthOut:
        return HealthOut(ok=True, schema_version=svc.store.version)

    for hook in startup_hooks:
        hook(app, svc)
    _serve_frontend(app, settings.frontend_dist)
    return app


def _serve_frontend(app: FastAPI, dist: Path) -> None:
    """The built console from the same origin; unknown non-API paths get index.html (client routes)."""
    if not (dist / "index.html").is_file():
        return
    root = dist.resolve()

    @app.get("/{path:path}", include_in_schema=False, response_model=None)
    def frontend(path: str, request: Request) -> FileResponse | JSONResponse:
        if path.startswith("api/") or path == "api":
            return JSONResponse({"detail": "Not Found"}, status_code=404)
        candidate = (root / path).resolve()
        if path and candidate.is_file() and candidate.is_relative_to(root):
            return FileResponse(candidate)
        return FileResponse(root / "index.html")
