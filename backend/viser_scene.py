"""The 3D knee view: thigh, shank and the orthosis at the knee, drawn by a viser server on loopback.

The console embeds this server's page in an iframe (URL from GET /api/viser). Telemetry arrives far
faster than a browser needs it, so `update` only keeps the newest sample and a render thread applies
it at a fixed rate: the picture never lags behind a queue of old samples.

Geometry is the sagittal plane (x forward, z up, knee axis along y). Knee angle 0 is full extension,
flexion positive swings the shank backwards; positive torque flexes the knee (project conventions).
The torque is drawn as an arc about the knee axis whose span grows with |tau| up to the 15 N m assist
requirement of CEP 2015 (sec. 2), blue when it flexes and amber when it extends.
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt
import viser

from controller.errors import ConfigurationError
from controller.modes import GaitPhase

if TYPE_CHECKING:
    from fastapi import FastAPI

    from backend.context import Services

#: Segment lengths of a 50th-percentile adult (metres); only the look depends on them.
THIGH_LENGTH_M = 0.42
SHANK_LENGTH_M = 0.43
HIP_HEIGHT_M = 0.92
#: Torque at which the arc is drawn at its full span: the assist requirement of CEP 2015.
FULL_SCALE_TORQUE_NM = 15.0
FULL_SCALE_ARC_RAD = math.radians(240.0)
ARC_RADIUS_M = 0.11
ARC_SEGMENTS = 32
#: Actuator housing sits on the lateral side of the knee.
LATERAL_OFFSET_M = 0.085

RGB = tuple[int, int, int]

FLEXION_COLOUR: RGB = (37, 99, 235)
EXTENSION_COLOUR: RGB = (217, 119, 6)
NO_PHASE_COLOUR: RGB = (148, 163, 184)
#: Stance phases in teals, swing phases in violets: a clinician reads stance/swing at a glance.
PHASE_COLOURS: dict[GaitPhase, RGB] = {
    GaitPhase.LOADING_RESPONSE: (13, 148, 136),
    GaitPhase.MID_STANCE: (15, 118, 110),
    GaitPhase.TERMINAL_STANCE: (17, 94, 89),
    GaitPhase.PRE_SWING: (20, 184, 166),
    GaitPhase.INITIAL_SWING: (139, 92, 246),
    GaitPhase.MID_SWING: (109, 40, 217),
    GaitPhase.TERMINAL_SWING: (91, 33, 182),
}


class KneeSample(Protocol):
    """What the scene reads from a telemetry sample (`controller.link.messages.TelemetrySample` fits)."""

    @property
    def t_s(self) -> float: ...
    @property
    def knee_angle_rad(self) -> float: ...
    @property
    def reference_angle_rad(self) -> float: ...
    @property
    def measured_torque_nm(self) -> float: ...
    @property
    def gait_phase(self) -> str: ...


@dataclass(frozen=True, slots=True)
class ScenePose:
    """What the render thread last applied (read by tests and by the replay slider)."""

    t_s: float
    knee_angle_rad: float
    reference_angle_rad: float
    torque_nm: float
    phase_colour: RGB


def rotation_about_knee_axis(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation about +y: positive flexion moves the foot to -x."""
    half = 0.5 * angle_rad
    return (math.cos(half), 0.0, math.sin(half), 0.0)


def phase_colour(gait_phase: str) -> RGB:
    try:
        return PHASE_COLOURS[GaitPhase(gait_phase)]
    except ValueError:
        return NO_PHASE_COLOUR


def torque_arc_points(knee_angle_rad: float, torque_nm: float) -> npt.NDArray[np.float32]:
    """Line segments (ARC_SEGMENTS, 2, 3) of the torque arc in the knee frame.

    The arc starts at the shank and turns the way the torque pushes it; its span is proportional to
    |torque| and saturates at FULL_SCALE_TORQUE_NM. Zero torque gives a degenerate (invisible) arc.
    """
    if not math.isfinite(torque_nm):
        torque_nm = 0.0
    fraction = max(-1.0, min(1.0, torque_nm / FULL_SCALE_TORQUE_NM))
    start = knee_angle_rad
    angles = start + np.linspace(0.0, fraction * FULL_SCALE_ARC_RAD, ARC_SEGMENTS + 1)
    # Shank direction for angle a is (-sin a, 0, -cos a) (rotation of -z about +y).
    xs = -ARC_RADIUS_M * np.sin(angles)
    zs = -ARC_RADIUS_M * np.cos(angles)
    ys = np.full_like(xs, LATERAL_OFFSET_M + 0.03)
    pts = np.stack([xs, ys, zs], axis=-1).astype(np.float32)
    return np.stack([pts[:-1], pts[1:]], axis=1)


class KneeScene:
    """A viser server showing the knee, posed from the newest telemetry sample.

    `update(sample)` is cheap and thread-safe (it only stores the sample); a render thread applies
    the newest one at `render_rate_hz`. `replay(samples)` shows a recorded session with a time slider.
    """

    def __init__(
        self,
        port: int,
        *,
        host: str = "127.0.0.1",
        render_rate_hz: float = 30.0,
        clock: Callable[[], float] = time.monotonic,
        start_render_thread: bool = True,
    ) -> None:
        if not (1 <= port <= 65535):
            raise ConfigurationError(f"port must be within 1..65535, got {port}")
        if not (math.isfinite(render_rate_hz) and 1.0 <= render_rate_hz <= 240.0):
            raise ConfigurationError(f"render_rate_hz must be within 1..240 Hz, got {render_rate_hz}")
        self._clock = clock
        self._period_s = 1.0 / render_rate_hz
        self._lock = threading.Lock()
        self._latest: KneeSample | None = None
        self._latest_version = 0
        self._applied_version = 0
        self._applied: ScenePose | None = None
        self._replay: list[KneeSample] = []
        self._replay_times: list[float] = []
        self._replay_slider: Any = None
        self._renders = 0
        self._stop = threading.Event()
        self.server = viser.ViserServer(host=host, port=port, label="Genu knee", verbose=False)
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
        if self._replay:
            return
        self._store(sample)

    def _store(self, sample: KneeSample) -> None:
        with self._lock:
            self._latest = sample
            self._latest_version += 1

    def replay(self, samples: Sequence[KneeSample]) -> None:
        """Show a recorded session: a GUI time slider picks the sample shown (live updates pause)."""
        ordered = sorted(samples, key=lambda s: s.t_s)
        if not ordered:
            raise ConfigurationError("replay needs at least one sample, got none")
        if self._replay_slider is not None:
            self._replay_slider.remove()
        self._replay = ordered
        self._replay_times = [s.t_s for s in ordered]
        t0, t1 = self._replay_times[0], self._replay_times[-1]
        step = max((t1 - t0) / 1000.0, 1e-3)
        slider = self.server.gui.add_slider(
            "Time (s)", min=t0, max=max(t1, t0 + step), step=step, initial_value=t0
        )
        self._replay_slider = slider
        self.server.gui.main_panel.expand()

        @slider.on_update
        def _(_event: Any) -> None:
            self.seek(float(slider.value))

        self.seek(t0)

    def seek(self, t_s: float) -> None:
        """In replay, show the last sample at or before `t_s`."""
        if not self._replay:
            raise ConfigurationError("seek needs a replay; call replay(samples) first")
        i = max(0, bisect.bisect_right(self._replay_times, t_s) - 1)
        self._store(self._replay[i])

    def live(self) -> None:
        """Leave replay: remove the slider; the next `update` shows live data again."""
        if self._replay_slider is not None:
            self._replay_slider.remove()
            self._replay_slider = None
            self.server.gui.main_panel.minimize()
        self._replay = []
        self._replay_times = []

    @property
    def replaying(self) -> bool:
        return bool(self._replay)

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
    def _render_loop(self) -> None:
        next_t = self._clock()
        while not self._stop.is_set():
            self.render_once()
            next_t += self._period_s
            delay = next_t - self._clock()
            if delay < 0:  # fell behind (busy machine): skip ahead rather than catch up
                next_t = self._clock()
                delay = 0.0
            self._stop.wait(delay)

    def _build_scene(self) -> None:
        self.server.gui.configure_theme(show_logo=False, show_share_button=False, brand_color=(15, 118, 110))
        # The console shows the numbers; the panel only carries the replay slider, so start minimized.
        self.server.gui.main_panel.minimize()
        # Side view from the lateral side, where the actuator sits.
        camera = self.server.initial_camera
        camera.position = (0.35, 1.25, 0.62)
        camera.look_at = (0.0, 0.0, HIP_HEIGHT_M - THIGH_LENGTH_M)
        camera.up = (0.0, 0.0, 1.0)
        scene = self.server.scene
        scene.set_up_direction("+z")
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
        angle = _finite_or(sample.knee_angle_rad, 0.0)
        reference = _finite_or(sample.reference_angle_rad, angle)
        torque = _finite_or(sample.measured_torque_nm, 0.0)
        colour = phase_colour(sample.gait_phase)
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
        self._applied = ScenePose(
            t_s=float(sample.t_s),
            knee_angle_rad=angle,
            reference_angle_rad=reference,
            torque_nm=torque,
            phase_colour=colour,
        )


def _finite_or(value: float, default: float) -> float:
    v = float(value)
    return v if math.isfinite(v) else default


def knee_scene_hook(port: int, *, host: str = "127.0.0.1") -> Callable[[FastAPI, Services], None]:
    """A `create_app(startup_hooks=...)` hook: start a KneeScene, feed it from the telemetry hub and
    publish its URL for GET /api/viser (services.extras["viser_url"])."""

    def hook(_app: FastAPI, svc: Services) -> None:
        scene = KneeScene(port, host=host)
        svc.extras["knee_scene"] = scene
        svc.extras["viser_url"] = scene.url
        if svc.hub is not None:
            svc.hub.add_listener(lambda samples: scene.update(samples[-1]))

    return hook
