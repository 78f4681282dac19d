"""The 3D knee view: thigh, shank and the orthosis at the knee, drawn by a viser server on loopback.

The console embeds the page through the backend's login (backend/viser_proxy.py). `update` keeps only
the newest sample and wakes a render thread, so the picture never lags behind a queue of old samples;
why and at what rate: docs/architecture.md, "The 3D knee view". Geometry: backend/knee_pose.py.
"""

from __future__ import annotations

import bisect
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import viser
from viser._messages import RemoveNotificationMessage

from backend.knee_pose import (
    _READOUT_STYLE,
    ARC_SEGMENTS,
    EXTENSION_COLOUR,
    FLEXION_COLOUR,
    HIP_HEIGHT_M,
    LATERAL_OFFSET_M,
    NO_PHASE_COLOUR,
    RGB,
    SHANK_LENGTH_M,
    THIGH_LENGTH_M,
    VIEWER_SOFTWARE_TOAST,
    KneeSample,
    ScenePose,
    pose_of,
    readout_html,
    rotation_about_knee_axis,
    torque_arc_points,
)
from controller.contract.errors import ConfigurationError

if TYPE_CHECKING:
    from fastapi import FastAPI

    from backend.context import Services

#: Poses per second at most; the console needs >= 30 Hz (issue 8).
DEFAULT_RENDER_RATE_HZ = 50.0
#: The only addresses a scene listens on: it has no login of its own (backend/viser_proxy.py has).
LOOPBACK_HOSTS = ("127.0.0.1", "localhost")


class KneeScene:
    """A viser server showing the knee, posed from the newest telemetry sample.

    `update(sample)` is cheap and thread-safe (it stores the sample and wakes the render thread); the
    render thread applies the newest one at once, at most `render_rate_hz` times a second, while a
    browser is connected (`render_once` poses it regardless).
    `replay(samples)` shows a recorded session with a time slider.
    """

    def __init__(
        self,
        port: int,
        *,
        host: str = "127.0.0.1",
        render_rate_hz: float = DEFAULT_RENDER_RATE_HZ,
        label: str = "Genu knee",
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        start_render_thread: bool = True,
    ) -> None:
        if not (1 <= port <= 65535):
            raise ConfigurationError(f"port must be within 1..65535, got {port}")
        if host not in LOOPBACK_HOSTS:
            raise ConfigurationError(
                f"host must be loopback ({', '.join(LOOPBACK_HOSTS)}), got {host!r}: browsers reach the"
                " 3D view through the backend's login (/viser/live/)"
            )
        if not (math.isfinite(render_rate_hz) and 1.0 <= render_rate_hz <= 240.0):
            raise ConfigurationError(f"render_rate_hz must be within 1..240 Hz, got {render_rate_hz}")
        self._clock = clock
        self._wall = wall_clock
        self._fresh = threading.Event()
        self._period_s = 1.0 / render_rate_hz
        self._lock = threading.Lock()
        self._latest: KneeSample | None = None
        self._latest_version = 0
        self._applied_version = 0
        self._applied: ScenePose | None = None
        # (samples, their times) replaced in one assignment: a seek on another thread never sees
        # the samples of one replay with the times of another.
        self._replay: tuple[Sequence[KneeSample], list[float]] = ((), [])
        self._replay_slider: Any = None
        self._renders = 0
        self._stop = threading.Event()
        self.server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        # A browser that connects is shown the newest sample at once (the render thread poses only
        # while one is connected).
        self.server.on_client_connect(self._wake_for_client)
        self._build_scene()
        self._thread: threading.Thread | None = None
        if start_render_thread:
            self._thread = threading.Thread(target=self._render_loop, name="genu-knee-scene", daemon=True)
            self._thread.start()

    # -- public API ---------------------------------------------------------------------------
    @property
    def host(self) -> str:
        return str(self.server.get_host())

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    @property
    def applied(self) -> ScenePose | None:
        """The pose the scene shows now (None before the first sample)."""
        return self._applied

    @property
    def render_count(self) -> int:
        return self._renders

    def update(self, sample: KneeSample) -> None:
        """Keep `sample` as the newest one; older unrendered samples are dropped, never queued.

        During a replay live samples are ignored, so the slider alone decides what is shown."""
        if self._replay[0]:
            return
        self._store(sample)

    def _store(self, sample: KneeSample) -> None:
        with self._lock:
            self._latest = sample
            self._latest_version += 1
        self._fresh.set()

    def replay(self, samples: Sequence[KneeSample], *, show_slider: bool = True) -> None:
        """Show a recorded session (live updates pause); `show_slider` adds a time slider in the view,
        otherwise `seek` alone (the console's slider) picks the sample shown."""
        ordered = sorted(samples, key=lambda s: s.t_s)
        if not ordered:
            raise ConfigurationError("replay needs at least one sample, got none")
        if self._replay_slider is not None:
            self._replay_slider.remove()
            self._replay_slider = None
        self._replay = (ordered, [s.t_s for s in ordered])
        t0, t1 = ordered[0].t_s, ordered[-1].t_s
        if not show_slider:
            self.seek(t0)
            return
        step = max((t1 - t0) / 1000.0, 1e-3)
        slider = self.server.gui.add_slider(
            "Time (s)", min=t0, max=max(t1, t0 + step), step=step, initial_value=t0
        )
        self._replay_slider = slider

        @slider.on_update
        def _(_event: Any) -> None:
            self.seek(float(slider.value))

        self.seek(t0)

    def seek(self, t_s: float) -> ScenePose:
        """In replay, show the last sample at or before `t_s` (the first one before the start);
        returns the pose the scene will show."""
        samples, times = self._replay
        if not samples:
            raise ConfigurationError("seek needs a replay; call replay(samples) first")
        if not math.isfinite(t_s):
            raise ConfigurationError(f"t_s must be a finite time in seconds, got {t_s}")
        sample = samples[max(0, bisect.bisect_right(times, t_s) - 1)]
        self._store(sample)
        return pose_of(sample)

    @property
    def replay_span_s(self) -> tuple[float, float] | None:
        """(first, last) sample time of the replay, None when live."""
        times = self._replay[1]
        return (times[0], times[-1]) if times else None

    def live(self) -> None:
        """Leave replay: remove the slider; the next `update` shows live data again."""
        if self._replay_slider is not None:
            self._replay_slider.remove()
            self._replay_slider = None
        self._replay = ((), [])

    @property
    def replaying(self) -> bool:
        return bool(self._replay[0])

    def render_once(self) -> bool:
        """Apply the newest sample if it is new; True when the scene changed."""
        with self._lock:
            sample, version = self._latest, self._latest_version
        if sample is None or version == self._applied_version:
            return False
        self._apply(sample)
        self._applied_version = version
        self._renders += 1
        return True

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.server.stop()

    def __enter__(self) -> KneeScene:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------
    def _wake_for_client(self, client: viser.ClientHandle) -> None:
        self._fresh.set()
        # The viewer announces software WebGL in a toast of its own over the view; the console says
        # it in a clinician's words beside the view (frontend/src/components/KneeView.tsx). The
        # toast is closed by the viewer's own message for closing a notification, by its id.
        client._websock_connection.queue_message(  # viser has no public handle for its own toasts
            RemoveNotificationMessage(uuid=VIEWER_SOFTWARE_TOAST)
        )

    def _render_loop(self) -> None:
        next_t = self._clock()
        while not self._stop.is_set():
            if not self._fresh.wait(0.25):  # wakes now and then to notice close()
                continue
            self._fresh.clear()  # before the check: a browser connecting after it wakes the loop again
            # Posing a scene nobody watches cost the backend about 60 ms of CPU a second at 50 Hz
            # (the live screen with its 3D view hidden, or no console open): the newest sample waits
            # for the next browser instead.
            if not self.server.get_clients():
                continue
            delay = next_t - self._clock()
            if delay > 0 and self._stop.wait(delay):  # at most render_rate_hz; samples meanwhile coalesce
                break
            posed_at = self._clock()
            if self.render_once():
                self.server.flush()  # send now, not at the end of viser's 1/60 s window
            # The next pose a whole period after this one began: after a late pose, a schedule kept
            # in phase would pose twice within one period (no catching up).
            next_t = posed_at + self._period_s

    def _build_scene(self) -> None:
        self.server.gui.configure_theme(
            show_logo=False, show_share_button=False, brand_color=(15, 118, 110), control_width="small"
        )
        # The panel carries the read-out of what the view shows (and the replay slider, if any).
        self._readout = self.server.gui.add_html(
            f'<div class="genu-knee-readout" style="{_READOUT_STYLE}">Waiting for telemetry</div>'
        )
        # Side view from the lateral side, where the actuator sits.
        camera = self.server.initial_camera
        camera.position = (0.35, 1.25, 0.62)
        camera.look_at = (0.0, 0.0, HIP_HEIGHT_M - THIGH_LENGTH_M)
        camera.up = (0.0, 0.0, 1.0)
        scene = self.server.scene
        scene.set_up_direction("+z")
        # Plain lights, no shadows, no image-based lighting: a clinic's browser (or a tablet) may
        # render WebGL in software, where shadow maps and environment lighting cost most of a frame.
        scene.configure_environment_map(hdri=None)
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        # A cheap sky/ground fill in place of the environment map, so skin and shells stay readable.
        scene.add_light_hemisphere(
            "/fill", sky_color=(255, 255, 255), ground_color=(180, 170, 160), intensity=1.2
        )
        scene.add_grid("/floor", width=1.2, height=1.2, cell_size=0.1, plane="xy")
        self._hip = scene.add_frame("/hip", show_axes=False, position=(0.0, 0.0, HIP_HEIGHT_M))
        skin: RGB = (226, 205, 186)
        shell: RGB = (71, 85, 105)
        scene.add_box(
            "/hip/thigh",
            dimensions=(0.13, 0.13, THIGH_LENGTH_M),
            color=skin,
            position=(0.0, 0.0, -THIGH_LENGTH_M / 2),
        )
        scene.add_box(
            "/hip/thigh_cuff",
            dimensions=(0.15, 0.02, 0.14),
            color=shell,
            position=(0.0, LATERAL_OFFSET_M, -THIGH_LENGTH_M + 0.14),
        )
        scene.add_box(
            "/hip/thigh_bar",
            dimensions=(0.025, 0.012, THIGH_LENGTH_M * 0.7),
            color=shell,
            position=(0.0, LATERAL_OFFSET_M, -THIGH_LENGTH_M * 0.65),
        )
        self._knee = scene.add_frame("/hip/knee", show_axes=False, position=(0.0, 0.0, -THIGH_LENGTH_M))
        # Actuator housing (motor, worm gear and spring, CEP 2015 Fig. 3) on the knee axis.
        self._housing = scene.add_cylinder(
            "/hip/knee/actuator",
            radius=0.055,
            height=0.05,
            color=NO_PHASE_COLOUR,
            wxyz=(math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0),
            position=(0.0, LATERAL_OFFSET_M, 0.0),
        )
        self._shank = scene.add_frame("/hip/knee/shank", show_axes=False)
        scene.add_box(
            "/hip/knee/shank/leg",
            dimensions=(0.11, 0.11, SHANK_LENGTH_M),
            color=skin,
            position=(0.0, 0.0, -SHANK_LENGTH_M / 2),
        )
        self._shank_cuff = scene.add_box(
            "/hip/knee/shank/cuff",
            dimensions=(0.13, 0.02, 0.12),
            color=NO_PHASE_COLOUR,
            position=(0.0, LATERAL_OFFSET_M, -0.16),
        )
        scene.add_box(
            "/hip/knee/shank/bar",
            dimensions=(0.025, 0.012, SHANK_LENGTH_M * 0.55),
            color=shell,
            position=(0.0, LATERAL_OFFSET_M, -SHANK_LENGTH_M * 0.3),
        )
        scene.add_box(
            "/hip/knee/shank/foot",
            dimensions=(0.24, 0.09, 0.06),
            color=skin,
            position=(0.06, 0.0, -SHANK_LENGTH_M - 0.03),
        )
        # Reference shank: a translucent ghost posed from the reference angle.
        self._ghost = scene.add_frame("/hip/knee/ghost", show_axes=False)
        scene.add_box(
            "/hip/knee/ghost/leg",
            dimensions=(0.1, 0.1, SHANK_LENGTH_M),
            color=(96, 165, 250),
            opacity=0.25,
            position=(0.0, 0.0, -SHANK_LENGTH_M / 2),
        )
        self._arc = scene.add_line_segments(
            "/hip/knee/torque_arc",
            points=torque_arc_points(0.0, 0.0),
            colors=FLEXION_COLOUR,
            thickness=0.012,
        )
        self._label = scene.add_label(
            "/hip/knee/torque_label", text="0.0 N·m", position=(0.0, LATERAL_OFFSET_M + 0.05, 0.16)
        )

    def _apply(self, sample: KneeSample) -> None:
        pose = pose_of(sample)
        angle, reference, torque, colour = (
            pose.knee_angle_rad,
            pose.reference_angle_rad,
            pose.torque_nm,
            pose.phase_colour,
        )
        with self.server.atomic():
            self._shank.wxyz = rotation_about_knee_axis(angle)
            self._ghost.wxyz = rotation_about_knee_axis(reference)
            self._arc.points = torque_arc_points(angle, torque)
            self._arc.colors = np.broadcast_to(
                np.array(FLEXION_COLOUR if torque >= 0 else EXTENSION_COLOUR, dtype=np.uint8),
                (ARC_SEGMENTS, 2, 3),
            ).copy()
            self._shank_cuff.color = colour
            self._housing.color = colour
            self._label.text = f"{torque:+.1f} N·m"
            self._readout.content = readout_html(pose, self._wall())
        self._applied = pose


class KneeViews:
    """The backend's two knee scenes: `live` follows telemetry; `replay_scene` (started on first use,
    on a free loopback port) shows recorded sessions, one at a time, for the review screen."""

    def __init__(
        self, live: KneeScene, *, host: str = "127.0.0.1", render_rate_hz: float = DEFAULT_RENDER_RATE_HZ
    ) -> None:
        self.live = live
        self._host = host
        self._rate_hz = render_rate_hz
        self._lock = threading.Lock()
        self._replay_scene: KneeScene | None = None
        #: The session the replay scene holds now (None before the first replay).
        self.replay_session_id: int | None = None

    def replay_scene(self) -> KneeScene:
        with self._lock:
            if self._replay_scene is None:
                self._replay_scene = KneeScene(
                    free_loopback_port(self._host),
                    host=self._host,
                    render_rate_hz=self._rate_hz,
                    label="Genu knee replay",
                )
            return self._replay_scene

    def current_replay(self) -> KneeScene | None:
        """The replay scene if one was started (never starts one)."""
        with self._lock:
            return self._replay_scene

    def follow(self, samples: Sequence[KneeSample]) -> None:
        """A telemetry hub listener: only the newest sample of each batch is kept."""
        if samples:
            self.live.update(samples[-1])

    def close(self) -> None:
        self.live.close()
        with self._lock:
            if self._replay_scene is not None:
                self._replay_scene.close()
                self._replay_scene = None


def free_loopback_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def knee_scene_hook(
    port: int, *, host: str = "127.0.0.1", render_rate_hz: float = DEFAULT_RENDER_RATE_HZ
) -> Callable[[FastAPI, Services], None]:
    """A `create_app(startup_hooks=...)` hook: start the live KneeScene, feed it from the telemetry hub
    (newest sample only) and publish it for the proxy (backend/viser_proxy.py) and the replay
    endpoints (services.extras["knee_views"])."""

    def hook(_app: FastAPI, svc: Services) -> None:
        scene = KneeScene(port, host=host, render_rate_hz=render_rate_hz)
        views = KneeViews(scene, host=host, render_rate_hz=render_rate_hz)
        svc.extras["knee_scene"] = scene
        svc.extras["knee_views"] = views
        if svc.hub is not None:
            svc.hub.add_listener(views.follow)

    return hook
