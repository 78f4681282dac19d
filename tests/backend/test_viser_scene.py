"""The 3D knee view: a real viser server on a free loopback port, posed from telemetry samples."""

from __future__ import annotations

import math
import socket
import subprocess
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import httpx
import numpy as np
import pytest
import viser
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from backend.accounts import create_account
from backend.app import build_services, create_app
from backend.context import Role
from backend.db import Store
from backend.device_link import DeviceLink
from backend.knee_pose import (
    ARC_SEGMENTS,
    FULL_SCALE_ARC_RAD,
    NO_PHASE_COLOUR,
    PHASE_COLOURS,
    rotation_about_knee_axis,
    torque_arc_points,
)
from backend.settings import BackendSettings
from backend.telemetry_hub import TelemetryHub
from backend.viser_scene import KneeScene, knee_scene_hook
from controller.errors import ConfigurationError
from controller.link.messages import TelemetrySample
from controller.modes import GaitPhase
from tests.backend.conftest import PASSWORD, login
from tests.backend.viser_client import ViserClient, wait_for_clients


@dataclass(frozen=True)
class Sample:
    t_s: float
    knee_angle_rad: float
    reference_angle_rad: float
    measured_torque_nm: float
    gait_phase: str


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def scene() -> KneeScene:
    knee = KneeScene(free_port(), start_render_thread=False)
    yield knee  # type: ignore[misc]
    knee.close()


def test_server_serves_its_page_on_loopback(scene: KneeScene) -> None:
    assert scene.host == "127.0.0.1"
    with urllib.request.urlopen(scene.url, timeout=5) as response:
        assert response.status == 200
        assert b"<html" in response.read(2000).lower()


def test_update_poses_shank_ghost_arc_and_colour(scene: KneeScene) -> None:
    assert scene.render_once() is False  # nothing to show yet
    scene.update(Sample(0.5, math.radians(40), math.radians(55), 8.0, GaitPhase.MID_SWING.value))
    assert scene.render_once() is True
    pose = scene.applied
    assert pose is not None
    assert np.allclose(scene._shank.wxyz, rotation_about_knee_axis(math.radians(40)))
    assert np.allclose(scene._ghost.wxyz, rotation_about_knee_axis(math.radians(55)))
    assert pose.phase_colour == PHASE_COLOURS[GaitPhase.MID_SWING]
    assert tuple(scene._shank_cuff.color) == PHASE_COLOURS[GaitPhase.MID_SWING]
    assert scene._label.text == "+8.0 N·m"
    # Nothing new: the render thread would not touch the scene.
    assert scene.render_once() is False


def test_only_the_newest_sample_is_rendered(scene: KneeScene) -> None:
    for i in range(100):
        scene.update(Sample(i * 0.005, math.radians(i * 0.5), 0.0, 0.0, ""))
    assert scene.render_once() is True
    assert scene.render_count == 1
    pose = scene.applied
    assert pose is not None and pose.t_s == pytest.approx(99 * 0.005)
    assert pose.phase_colour == NO_PHASE_COLOUR


def test_render_thread_applies_samples_by_itself() -> None:
    with KneeScene(free_port(), render_rate_hz=60.0) as knee, ViserClient(knee.port):
        wait_for_clients(knee.server)
        knee.update(Sample(1.0, 0.3, 0.2, -4.0, GaitPhase.LOADING_RESPONSE.value))
        deadline = time.monotonic() + 3.0
        while knee.applied is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert knee.applied is not None
        assert knee.applied.knee_angle_rad == pytest.approx(0.3)


def test_render_thread_shows_the_newest_sample_at_most_at_its_rate() -> None:
    """Samples faster than the rate coalesce: never more poses than the rate allows, and the last
    sample is the one left on show (with the time it was applied, for the latency figures)."""
    with KneeScene(free_port(), render_rate_hz=20.0) as knee, ViserClient(knee.port):
        wait_for_clients(knee.server)
        start = time.monotonic()
        for i in range(100):  # 0.5 s at 200 Hz
            knee.update(Sample(i * 0.005, math.radians(i * 0.5), 0.0, 0.0, ""))
            time.sleep(0.005)
        deadline = time.monotonic() + 5.0
        while (knee.applied is None or knee.applied.t_s < 99 * 0.005) and time.monotonic() < deadline:
            time.sleep(0.01)
        elapsed_total = time.monotonic() - start
        assert knee.applied is not None and knee.applied.t_s == pytest.approx(99 * 0.005)
        assert 1 <= knee.render_count <= 20.0 * elapsed_total + 1
        applied = float(knee._readout.content.split('data-applied-unix-s="')[1].split('"')[0])
        assert abs(applied - time.time()) < 60.0


def test_render_thread_poses_only_while_a_browser_is_connected() -> None:
    """Nobody connected: samples are kept, the scene is left alone. A browser connects: the newest
    sample is posed at once, without waiting for another one. It leaves: posing stops again."""
    with KneeScene(free_port(), render_rate_hz=50.0) as knee:
        for i in range(20):
            knee.update(Sample(i * 0.01, math.radians(i), 0.0, 0.0, ""))
            time.sleep(0.01)
        time.sleep(0.2)
        assert knee.render_count == 0 and knee.applied is None

        with ViserClient(knee.port):
            wait_for_clients(knee.server)
            deadline = time.monotonic() + 2.0
            while knee.applied is None and time.monotonic() < deadline:
                time.sleep(0.01)
            assert knee.applied is not None and knee.applied.t_s == pytest.approx(19 * 0.01)

        deadline = time.monotonic() + 3.0
        while knee.server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not knee.server.get_clients()
        shown = knee.render_count
        knee.update(Sample(5.0, 0.5, 0.0, 0.0, ""))
        time.sleep(0.2)
        assert knee.render_count == shown and knee.applied.t_s == pytest.approx(19 * 0.01)


def test_torque_arc_span_is_proportional_and_saturates() -> None:
    def span(torque: float) -> float:
        pts = torque_arc_points(0.0, torque)
        start, end = pts[0, 0], pts[-1, 1]
        a0 = math.atan2(-start[0], -start[2])
        a1 = math.atan2(-end[0], -end[2])
        return float(np.unwrap([a0, a1])[1] - a0)

    assert torque_arc_points(0.0, 5.0).shape == (ARC_SEGMENTS, 2, 3)
    assert span(3.75) == pytest.approx(FULL_SCALE_ARC_RAD / 4, rel=1e-3)
    assert span(-3.75) == pytest.approx(-FULL_SCALE_ARC_RAD / 4, rel=1e-3)
    assert span(0.0) == pytest.approx(0.0)
    # Saturation at full scale (15 N m) and a non-finite torque drawn as none.
    assert np.allclose(torque_arc_points(0.0, 100.0), torque_arc_points(0.0, 15.0))
    assert np.allclose(torque_arc_points(0.0, float("nan")), torque_arc_points(0.0, 0.0))


def test_replay_slider_seeks_to_the_sample_at_that_time(scene: KneeScene) -> None:
    samples = [Sample(t * 0.1, math.radians(t), 0.0, 0.0, "") for t in range(50)]
    scene.replay(list(reversed(samples)))
    assert scene.replaying
    scene.render_once()
    assert scene.applied is not None and scene.applied.t_s == pytest.approx(0.0)
    scene.seek(2.34)
    scene.render_once()
    assert scene.applied.t_s == pytest.approx(2.3)
    assert scene.applied.knee_angle_rad == pytest.approx(math.radians(23))
    scene._replay_slider.value = 4.0  # as the slider in the page would
    scene.render_once()
    assert scene.applied.t_s == pytest.approx(4.0)
    # Live telemetry does not fight the slider during a replay ...
    scene.update(Sample(99.0, 1.0, 0.0, 0.0, ""))
    assert scene.render_once() is False
    assert scene.applied.t_s == pytest.approx(4.0)
    # ... and shows again once the replay is left.
    scene.live()
    assert not scene.replaying
    scene.update(Sample(99.0, 1.0, 0.0, 0.0, ""))
    assert scene.render_once() is True
    assert scene.applied.t_s == pytest.approx(99.0)


def test_replay_and_seek_refuse_missing_samples(scene: KneeScene) -> None:
    with pytest.raises(ConfigurationError, match="at least one sample"):
        scene.replay([])
    with pytest.raises(ConfigurationError, match="replay"):
        scene.seek(1.0)


def test_bad_arguments_are_refused_with_the_limit() -> None:
    with pytest.raises(ConfigurationError, match="port"):
        KneeScene(0)
    with pytest.raises(ConfigurationError, match="render_rate_hz"):
        KneeScene(free_port(), render_rate_hz=float("nan"))


def _telemetry(seq: int, knee_angle_rad: float) -> TelemetrySample:
    values = dict.fromkeys(TelemetrySample.field_names(), 0.0)
    values.update(
        seq=seq,
        drive_state="OPERATION_ENABLED",
        mode="transparent",
        torque_controller="hinf",
        gait_phase=GaitPhase.TERMINAL_STANCE.value,
        knee_angle_rad=knee_angle_rad,
        reference_angle_rad=0.1,
        measured_torque_nm=3.0,
        overrun=False,
        limit_flags=0,
        fault="",
    )
    return TelemetrySample(**values)  # type: ignore[arg-type]


def test_startup_hook_publishes_the_url_and_follows_the_hub(tmp_path: Path) -> None:
    settings = BackendSettings(db_path=tmp_path / "genu.sqlite")
    port = free_port()
    app = create_app(settings, startup_hooks=(knee_scene_hook(port),))
    scene: KneeScene = app.state.services.extras["knee_scene"]
    with app.state.services.store.write() as db:
        create_account(db, username="clinician", display_name="C", role=Role.CLINICIAN,
                       password=PASSWORD, now=0.0)  # fmt: skip
    try:
        with TestClient(app) as client:
            assert client.get("/api/viser").status_code == 401  # the path needs a login
            login(client, "clinician")
            assert client.get("/api/viser").json() == {"url": "/viser/live/"}  # on this origin
            assert scene.port == port and scene.host == "127.0.0.1"
    finally:
        scene.close()

    # With a controller link the hub hands every batch to the scene; the newest sample wins.
    svc = build_services(settings, None)
    svc.hub = TelemetryHub(cast(DeviceLink, object()), None)
    knee_scene_hook(free_port())(app, svc)
    scene = svc.extras["knee_scene"]
    try:
        svc.hub.publish([_telemetry(1, 0.2), _telemetry(2, 0.7)])
        scene.render_once()
        assert scene.applied is not None
        assert scene.applied.knee_angle_rad == pytest.approx(0.7)
        assert scene.applied.phase_colour == PHASE_COLOURS[GaitPhase.TERMINAL_STANCE]
    finally:
        scene.close()
        svc.store.close()


# -- replay endpoints -------------------------------------------------------------------------


def _recorded_session(env, client, *, is_demo: bool, samples: int = 1000) -> int:
    patient = env.create_patient(client, is_demo=is_demo)
    session = client.post(
        "/api/sessions",
        json={
            "patient_id": patient["id"],
            "mode": "transparent",
            "device": "simulated",
            "device_serial": "S",
        },
    ).json()
    assert client.post(f"/api/sessions/{session['id']}/start").status_code == 200
    env.controller.produce(samples)
    env.pump()
    assert client.post(f"/api/sessions/{session['id']}/stop").status_code == 200
    return int(session["id"])


@pytest.fixture
def views_env(env):
    """The backend test app with its 3D views started as `genu serve` starts them."""
    knee_scene_hook(free_port())(env.app, env.svc)
    views = env.svc.extras["knee_views"]
    yield env
    views.close()


def test_replay_loads_a_decimated_session_and_seeks(views_env) -> None:
    env = views_env
    clinician = env.client(Role.CLINICIAN)
    sid = _recorded_session(env, clinician, is_demo=False)
    r = clinician.post(f"/api/sessions/{sid}/replay")
    assert r.status_code == 200, r.text
    body = r.json()
    # 1000 samples of the 200 Hz stand-in, kept at 50 samples/s: every 4th.
    assert body["stride"] == 4 and body["samples"] == 250
    assert body["t_start_s"] == pytest.approx(0.0) and body["t_end_s"] == pytest.approx(996 / 200)
    assert body["url"] == "/viser/replay/"  # on this origin, through the login (test_viser_proxy.py)
    page = clinician.get(body["url"])
    assert page.status_code == 200 and "<title>Viser</title>" in page.text
    views = env.svc.extras["knee_views"]
    replay = views.current_replay()
    assert replay is not None and replay.replaying and not views.live.replaying

    seek = clinician.post(f"/api/sessions/{sid}/replay/seek", json={"t_s": 2.51})
    assert seek.status_code == 200, seek.text
    pose = seek.json()
    assert pose["seq"] == 500 and pose["t_s"] == pytest.approx(2.5)  # last kept sample at or before
    recorded = env.controller.make_sample(500)
    assert pose["knee_angle_deg"] == pytest.approx(math.degrees(recorded.knee_angle_rad))
    assert pose["torque_nm"] == pytest.approx(recorded.measured_torque_nm)
    replay.render_once()
    assert replay.applied is not None and replay.applied.seq == 500
    assert 'data-seq="500"' in replay._readout.content

    # Out of the session's time span, or not a number: 422 naming t_s and the limit.
    late = clinician.post(f"/api/sessions/{sid}/replay/seek", json={"t_s": 99.0})
    assert late.status_code == 422 and late.json()["detail"][0]["loc"] == ["body", "t_s"]
    assert "0.000 to 4.980 s" in late.text
    nan = clinician.post(
        f"/api/sessions/{sid}/replay/seek",
        content=b'{"t_s": NaN}',
        headers={"content-type": "application/json"},
    )
    assert nan.status_code == 422 and "t_s" in nan.text


def test_replay_follows_the_role_rules(views_env) -> None:
    env = views_env
    clinician, trainee, admin = (env.client(r) for r in (Role.CLINICIAN, Role.TRAINEE, Role.ADMIN))
    demo = _recorded_session(env, clinician, is_demo=True, samples=200)
    real_patient = _recorded_session(env, clinician, is_demo=False, samples=200)
    assert trainee.post(f"/api/sessions/{demo}/replay").status_code == 200
    assert trainee.post(f"/api/sessions/{demo}/replay/seek", json={"t_s": 0.5}).status_code == 200
    # A trainee never learns of a non-demo patient's session; an admin has no care role.
    assert trainee.post(f"/api/sessions/{real_patient}/replay").status_code == 404
    assert trainee.post(f"/api/sessions/{real_patient}/replay/seek", json={"t_s": 0.5}).status_code == 404
    assert admin.post(f"/api/sessions/{demo}/replay").status_code == 403
    assert env.client().post(f"/api/sessions/{demo}/replay").status_code == 401
    # Seeking in a session the replay scene does not hold (another review took it over) is a conflict.
    assert clinician.post(f"/api/sessions/{real_patient}/replay").status_code == 200
    taken = trainee.post(f"/api/sessions/{demo}/replay/seek", json={"t_s": 0.5})
    assert taken.status_code == 409 and f"session {real_patient}" in taken.text
    # State-changing: without the CSRF header the request is refused.
    bare = TestClient(env.app)
    bare.cookies.update(clinician.cookies)
    assert bare.post(f"/api/sessions/{demo}/replay").status_code == 403
    actions = [
        r["action"]
        for r in env.svc.store.query_all("SELECT action FROM audit_log WHERE target_type = 'session'", ())
    ]
    assert actions.count("session.replay") == 2


def test_replay_needs_samples_and_a_running_view(env) -> None:
    clinician = env.client(Role.CLINICIAN)
    patient = env.create_patient(clinician)
    empty = clinician.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    ).json()["id"]
    # Without the 3D view (tests, `genu serve --viser-port 0`): 503 with the reason.
    r = clinician.post(f"/api/sessions/{empty}/replay")
    assert r.status_code == 503 and "3D view" in r.text
    knee_scene_hook(free_port())(env.app, env.svc)
    try:
        r = clinician.post(f"/api/sessions/{empty}/replay")
        assert r.status_code == 409 and "no recorded samples" in r.text
        seek = clinician.post(f"/api/sessions/{empty}/replay/seek", json={"t_s": 0.0})
        assert seek.status_code == 409
    finally:
        env.svc.extras["knee_views"].close()


def test_the_replay_view_is_shown_only_to_who_may_see_its_session(views_env) -> None:
    env = views_env
    clinician, trainee = env.client(Role.CLINICIAN), env.client(Role.TRAINEE)
    real = _recorded_session(env, clinician, is_demo=False)
    assert clinician.post(f"/api/sessions/{real}/replay").status_code == 200
    assert clinician.get("/viser/replay/").status_code == 200
    assert trainee.get("/viser/replay/").status_code == 404  # a real patient's session: not for trainees
    demo = _recorded_session(env, clinician, is_demo=True)
    assert trainee.post(f"/api/sessions/{demo}/replay").status_code == 200
    assert trainee.get("/viser/replay/").status_code == 200
    # The trainee's open replay socket ends once a clinician loads a real patient's session into it.
    protocol = f"viser-v{viser.__version__}"
    with trainee.websocket_connect("/viser/replay", subprotocols=[protocol]) as socket_:
        assert socket_.accepted_subprotocol == protocol
        socket_.receive_bytes()  # the scene, forwarded from viser
        assert clinician.post(f"/api/sessions/{real}/replay").status_code == 200
        deadline = time.monotonic() + 10.0
        with pytest.raises(WebSocketDisconnect):
            while time.monotonic() < deadline:
                socket_.receive_bytes()


def test_genu_serve_runs_the_knee_view_on_its_port(tmp_path: Path) -> None:
    """`genu serve` itself (a process, as `genu demo` starts it) publishes its 3D view."""
    from controller.processes import genu_argv

    port, viser_port = free_port(), free_port()
    store = Store(tmp_path / "genu.sqlite", BackendSettings.model_fields["migrations_dir"].default)
    with store.write() as db:
        create_account(db, username="clinician", display_name="C", role=Role.CLINICIAN,
                       password=PASSWORD, now=0.0)  # fmt: skip
    store.close()
    argv = genu_argv(
        "serve", "--no-controller", "--port", str(port), "--viser-port", str(viser_port),
        "--db", str(tmp_path / "genu.sqlite"),
    )  # fmt: skip
    with (tmp_path / "serve.log").open("wb") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120.0  # a loaded machine starts it slowly
        while True:
            try:
                httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=2)
                break
            except httpx.HTTPError:
                assert proc.poll() is None, (tmp_path / "serve.log").read_text()
                assert time.monotonic() < deadline, "genu serve did not answer within 120 s"
                time.sleep(0.2)
        with httpx.Client(base_url=f"http://127.0.0.1:{port}") as client:
            client.post("/api/auth/login", json={"username": "clinician", "password": PASSWORD})
            answer = client.get("/api/viser")
            assert answer.json() == {"url": "/viser/live/"}
            assert client.get(answer.json()["url"]).status_code == 200  # through the backend
        with urllib.request.urlopen(f"http://127.0.0.1:{viser_port}/", timeout=5) as page:
            assert page.status == 200  # the viser server on its loopback port
    finally:
        proc.terminate()
        proc.wait(timeout=20)
