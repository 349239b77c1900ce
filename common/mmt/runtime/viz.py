"""Rerun logging for the master and slave nodes (one shared recording, low overhead).

Both processes create a :class:`VizLogger` with the same ``application_id`` and
``recording_id``; Rerun merges their streams into one recording, in the live viewer and
when their ``.rrd`` files are opened together. Every entity lives under ``/master/...``,
``/slave/...`` or the shared ``/world/...``. Time is simulation time on the ``sim_time``
timeline (a duration, seconds).

Cost control at 1 kHz: scalars are decimated to ``scalar_rate_hz`` (all series share the
sample ticks), buffered in numpy arrays and sent with ``send_columns`` every
``flush_every_ticks`` ticks (the full-rate data is in telemetry); 3D is decimated per entity to
``rate_3d_hz`` (the skipped calls cost a dict lookup); joint states are buffered too and
sent as columns of joint transforms computed by ``rerun.urdf.UrdfTree``.

See docs/DESIGN.md, section "Rerun", for the entity paths the nodes use.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from mmt.core.errors import ConfigError
from mmt.core.perception import JND_FRACTION
from mmt.runtime.blueprint import (
    AXIS_COLORS,
    AXIS_NAMES,
    MEASURED_COLOR,
    TIMELINE,
    default_blueprint,
    jnd_label,
)
from mmt.runtime.rerun_config import RerunConfig, parse_rerun_arg
from mmt.runtime.rerun_sinks import plan_sinks

__all__ = ["JND_PCT", "Box", "Role", "VizLogger"]

Role = Literal["master", "slave"]
JND_PCT = 100.0 * JND_FRACTION
"""Force just-noticeable difference in percent, drawn as a line on the error plot."""
#: a VE contact square is logged again once it moved this far (m), see log_ve_surfaces
VE_SURFACE_MOVE_M = 0.002

OBJECT_ALPHA = 150
"""Objects are drawn translucent so the force arrows (head at the contact) stay visible."""
PANDA_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))

# Entity paths (absolute). Time series are logged with paths relative to the role
# (``"force/measured_N"`` from the slave becomes ``/slave/force/measured_N``).
WORLD_OBJECTS = "/world/objects"
ROBOT_ROOT = "/slave/panda"  # URDF geometry (UrdfTree entity prefix "slave")
ROBOT_TF = "/slave/tf"  # one entity per arm joint: /slave/tf/panda_joint1 ...
ROBOT_BASE_TF = "/world/robot_base"  # static: frame panda_link0 = world frame


def _arr(x: npt.ArrayLike) -> npt.NDArray[np.float64]:
    return np.asarray(x, dtype=np.float64)


# --------------------------------------------------------------------------- buffers


@dataclass
class _Series:
    """A fixed-capacity buffer of (t, value-vector) rows for one scalar entity."""

    width: int
    capacity: int
    t: npt.NDArray[np.float64] = field(init=False)
    v: npt.NDArray[np.float64] = field(init=False)
    n: int = 0

    def __post_init__(self) -> None:
        self.t = np.empty(self.capacity)
        self.v = np.empty((self.capacity, self.width))


@dataclass(frozen=True)
class Box:
    """An axis-aligned box of the scene (world frame, metres, RGB 0–255)."""

    name: str
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    color: tuple[int, int, int] = (160, 160, 160)


# --------------------------------------------------------------------------- logger


class VizLogger:
    """One process's Rerun stream. All methods are no-ops when the mode is ``off``."""

    def __init__(
        self,
        role: Role,
        application_id: str,
        recording_id: str,
        run_dir: Path | str | None,
        mode: RerunConfig | str | Sequence[str] | None = None,
        *,
        send_blueprint: bool = True,
        scheme_views: bool = False,
    ) -> None:
        if role not in ("master", "slave"):
            raise ConfigError(f"viz.role: {role!r} is not 'master' or 'slave'")
        self.role: Role = role
        self.cfg = mode if isinstance(mode, RerunConfig) else parse_rerun_arg(mode)
        self.plan = plan_sinks(self.cfg, role, Path(run_dir) if run_dir is not None else None)
        self.enabled = self.plan.mode != "off"
        self._min_dt_3d = 1.0 / self.cfg.rate_3d_hz
        self._min_dt_sc = 1.0 / self.cfg.scalar_rate_hz
        self._flush_dt = self.cfg.flush_every_ticks * self.cfg.dt_s
        self._capacity = int(np.ceil(self._flush_dt * self.cfg.scalar_rate_hz)) + 8
        self._sc_last = -np.inf
        self._last_flush_t = -np.inf
        self._last_3d: dict[str, float] = {}
        self._series: dict[str, _Series] = {}
        self._joint_t: list[float] = []
        self._joint_q: list[npt.NDArray[np.float64]] = []
        self._urdf: Any = None
        self._static_done: set[str] = set()
        self._series_rel: dict[str, _Series] = {}
        self._tracks: dict[str, tuple[str, list[float], list[Any], list[Any]]] = {}
        self._ve_logged: dict[str, tuple[tuple[int, ...], list[float]]] = {}  # axes, centres
        self._closed = False
        # realtime: the periodic flush is cut into jobs run one per tick's slack (flush_step)
        self.defer_flush = False
        self._jobs: list[Callable[[], None]] = []
        self.rec: Any = None
        if not self.enabled:
            return
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        sinks: list[Any] = []
        if self.plan.rrd_path is not None:
            self.plan.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.plan.rrd_path)))
        if self.plan.mode == "spawn":
            rr.spawn(
                port=self.cfg.port,
                connect=False,
                executable_path=self.plan.spawn_binary,
                hide_welcome_screen=True,
            )
        if self.plan.url is not None:
            sinks.append(rr.GrpcSink(self.plan.url))
        blueprint = default_blueprint(scheme_views) if send_blueprint else None
        self.rec.set_sinks(*sinks, default_blueprint=blueprint)

    # ---------------------------------------------------------------- path helpers

    def path(self, rel: str) -> str:
        """Absolute entity path: ``"force/x"`` → ``/<role>/force/x``; absolute kept."""
        return rel if rel.startswith("/") else f"/{self.role}/{rel}"

    def due_3d(self, path: str, t_s: float) -> bool:
        """True (and marks it) if the 3D entity ``path`` is due at ``t_s`` (decimation)."""
        last = self._last_3d.get(path)
        if last is not None and t_s - last < self._min_dt_3d - 1e-9 and t_s >= last:
            return False
        self._last_3d[path] = t_s
        return True

    def _set_time(self, t_s: float) -> None:
        self.rec.set_time(TIMELINE, duration=t_s)

    # ---------------------------------------------------------------- static scene

    def log_static_scene(self, objects: Sequence[Box | Mapping[str, Any]]) -> None:
        """Objects as translucent boxes under ``/world/objects/<name>`` (static)."""
        if not self.enabled:
            return
        rr = self._rr
        for obj in objects:
            box = obj if isinstance(obj, Box) else Box(**dict(obj))
            self.rec.log(
                f"{WORLD_OBJECTS}/{box.name}",
                rr.Boxes3D(
                    centers=[box.center],
                    half_sizes=[box.half_size],
                    colors=[(*box.color[:3], OBJECT_ALPHA)],
                    fill_mode="solid",
                    labels=[box.name],
                ),
                static=True,
            )

    def log_robot_urdf(self) -> None:
        """The Panda (example-robot-data URDF) under ``/slave/panda``, static, once."""
        if not self.enabled or self._urdf is not None:
            return
        from rerun.urdf import UrdfTree

        from mmt.core.assets import panda_urdf_path, ros_package_path

        os.environ.setdefault("ROS_PACKAGE_PATH", str(ros_package_path()))
        self._urdf = UrdfTree.from_file_path(
            panda_urdf_path(),
            entity_path_prefix=ROBOT_ROOT.strip("/").split("/")[0],
            static_transform_entity_path=f"{ROBOT_ROOT}/tf_static",
        )
        self._urdf.log_urdf_to_recording(self.rec)
        root = self._urdf.root_link().name
        self.rec.log(
            ROBOT_BASE_TF,
            self._rr.Transform3D(parent_frame="tf#/world", child_frame=root),
            static=True,
        )

    def log_joint_state(self, t_s: float, q: npt.ArrayLike) -> None:
        """Arm joint angles (7,), decimated, buffered; sent as joint transforms on flush."""
        if not self.enabled or not self.due_3d(ROBOT_TF, t_s):
            return
        if self._urdf is None:
            self.log_robot_urdf()
        self._joint_t.append(t_s)
        self._joint_q.append(_arr(q).reshape(7).copy())

    def _flush_joints(self) -> None:
        if not self._joint_t:
            return
        rr = self._rr
        times = rr.TimeColumn(TIMELINE, duration=np.asarray(self._joint_t))
        q = np.stack(self._joint_q)
        for i, name in enumerate(PANDA_ARM_JOINTS):
            joint = self._urdf.get_joint_by_name(name)
            cols = joint.compute_transform_columns(q[:, i].tolist(), clamp=False)
            self.rec.send_columns(f"{ROBOT_TF}/{name}", indexes=[times], columns=cols)
        self._joint_t.clear()
        self._joint_q.clear()

    # ---------------------------------------------------------------- 3D, decimated

    def log_pose(
        self,
        t_s: float,
        path: str,
        p: npt.ArrayLike,
        quat_wxyz: npt.ArrayLike,
        axis_length: float = 0.08,
    ) -> None:
        """A pose as a frame with axes (e.g. ``scene/tool_actual``), decimated."""
        full = self.path(path)
        if not self.enabled or not self.due_3d(full, t_s):
            return
        rr = self._rr
        if full not in self._static_done:
            self._static_done.add(full)
            self.rec.log(full, rr.TransformAxes3D(axis_length), static=True)
        q = np.asarray(quat_wxyz, dtype=np.float64).reshape(4)
        self._track(full, "pose", t_s, _arr(p).reshape(3), q[[1, 2, 3, 0]])

    def log_force_arrow(
        self,
        t_s: float,
        path: str,
        point: npt.ArrayLike,
        f_N: npt.ArrayLike,
        scale: float = 0.01,
        color: tuple[int, ...] = MEASURED_COLOR,
        radius: float = 0.006,
    ) -> None:
        """A force acting at ``point`` (the tool tip) as an arrow whose head is at the point
        (``scale`` metres per newton): the contact force pushing the tool points out of the
        object into the tip, visible through the translucent object. Decimated."""
        full = self.path(path)
        if not self.enabled or not self.due_3d(full, t_s):
            return
        arrows = self._rr.Arrows3D
        if full not in self._static_done:
            self._static_done.add(full)
            self.rec.log(full, arrows.from_fields(colors=[color], radii=[radius]), static=True)
        vec = _arr(f_N).reshape(3) * scale
        self._track(full, "arrow", t_s, _arr(point).reshape(3) - vec, vec)

    def _track(
        self,
        full: str,
        kind: str,
        t_s: float,
        a: npt.NDArray[np.float64],
        b: npt.NDArray[np.float64],
    ) -> None:
        """Buffer a decimated 3D sample; sent with the scalars (one consistent lag)."""
        tr = self._tracks.get(full)
        if tr is None:
            tr = self._tracks[full] = (kind, [], [], [])
        tr[1].append(t_s)
        tr[2].append(a)
        tr[3].append(b)

    def _flush_tracks(self) -> None:
        rr = self._rr
        for full, (kind, ts, a, b) in self._tracks.items():
            if not ts:
                continue
            times = rr.TimeColumn(TIMELINE, duration=np.asarray(ts))
            if kind == "pose":
                cols = rr.Transform3D.columns(translation=np.stack(a), quaternion=np.stack(b))
            else:
                cols = rr.Arrows3D.columns(origins=np.stack(a), vectors=np.stack(b))
            self.rec.send_columns(full, indexes=[times], columns=cols)
            ts.clear()
            a.clear()
            b.clear()

    def log_points(
        self,
        t_s: float,
        path: str,
        points: npt.ArrayLike,
        radius: float = 0.01,
        color: tuple[int, int, int] = (255, 255, 255),
    ) -> None:
        """Points (e.g. contact origins), decimated."""
        full = self.path(path)
        if not self.enabled or not self.due_3d(full, t_s):
            return
        self._set_time(t_s)
        self.rec.log(
            full,
            self._rr.Points3D(_arr(points).reshape(-1, 3), radii=radius, colors=[color]),
        )

    def log_ve_surfaces(
        self,
        t_s: float,
        origin_m: npt.ArrayLike,
        direction: npt.ArrayLike,
        contact: npt.ArrayLike,
        path: str = "scene/ve_surfaces",
        half_extent: float = 0.04,
        center_m: npt.ArrayLike | None = None,
    ) -> None:
        """The master VE's contact surfaces: a thin square per axis in contact, at the
        contact origin, normal to that axis, centred on ``center_m`` (default: origin).
        Decimated, and logged only when it changed (another axis in contact, or a square
        moved by more than :data:`VE_SURFACE_MOVE_M`): the viewer keeps showing the last
        one, and a ``Boxes3D`` log costs about 0.5 ms."""
        full = self.path(path)
        if not self.enabled or not self.due_3d(full, t_s):
            return
        o = [float(x) for x in np.ravel(origin_m)]
        c = o if center_m is None else [float(x) for x in np.ravel(center_m)]
        d, on = np.ravel(direction), np.ravel(contact)
        axes = tuple(i for i in range(3) if bool(on[i]) and int(d[i]) != 0)
        centers = [[o[j] if j == i else c[j] for j in range(3)] for i in axes]
        flat = [x for ctr in centers for x in ctr]
        last = self._ve_logged.get(full)
        if last is not None and last[0] == axes:
            moved = max((abs(a - b) for a, b in zip(last[1], flat, strict=True)), default=0.0)
            if moved <= VE_SURFACE_MOVE_M:
                return
        self._ve_logged[full] = (axes, flat)
        halves = [[0.001 if j == i else half_extent for j in range(3)] for i in axes]
        self._set_time(t_s)
        self.rec.log(
            full,
            self._rr.Boxes3D(
                centers=np.reshape(centers, (-1, 3)),
                half_sizes=np.reshape(halves, (-1, 3)),
                colors=[(80, 200, 255, 60)],
                fill_mode="solid",
            ),
        )

    # ---------------------------------------------------------------- scalars, batched

    def _scalar_due(self, t_s: float) -> bool:
        """Scalar decimation (all series share the sample ticks) and the periodic flush."""
        last = self._sc_last
        if t_s == last:
            return True
        if last < t_s < last + self._min_dt_sc - 1e-9:
            return False
        self._sc_last = t_s
        if not (0.0 <= t_s - self._last_flush_t < self._flush_dt):
            if self.defer_flush and not self._jobs:
                self._queue_flush()
            else:  # not deferred, or the last flush's jobs never found slack: all now
                self.flush()
            self._last_flush_t = t_s
        return True

    def scalars_due(self, t_s: float) -> bool:
        """True if scalars logged at ``t_s`` would be kept (1 tick in 4 at 250 Hz): callers
        skip building their value dict otherwise (that costs more than the logging)."""
        return self.enabled and self._scalar_due(t_s)

    def scalar(self, t_s: float, path: str, value: float | npt.ArrayLike) -> None:
        """Buffer one sample of a time series (a float, or a vector: one line per item)."""
        if not self.enabled or not self._scalar_due(t_s):
            return
        s = self._series_rel.get(path)
        if s is None:
            full = self.path(path)
            s = self._series.get(full) or self._new_series(full, np.size(value))
            self._series_rel[path] = s
        if s.n == s.capacity:
            self.flush()
        s.t[s.n] = t_s
        s.v[s.n] = value
        s.n += 1

    def scalars(self, t_s: float, values: Mapping[str, float | npt.ArrayLike]) -> None:
        """Buffer one sample of several time series (call every tick; decimated to
        ``scalar_rate_hz``); sent with ``send_columns`` every ``flush_every_ticks``."""
        if not self.enabled or not self._scalar_due(t_s):
            return
        series = self._series_rel
        for path, value in values.items():
            s = series.get(path)
            if s is None or s.n == s.capacity:
                self.scalar(t_s, path, value)  # slow path: new series or full buffer
                continue
            s.t[s.n] = t_s
            s.v[s.n] = value
            s.n += 1

    def log_force_error(
        self,
        t_s: float,
        f_rendered_N: npt.ArrayLike,
        f_measured_N: npt.ArrayLike,
        contact_N: float = 1.0,
    ) -> None:
        """Master: error (3,) [N] always; relative error ‖f_r − f_m‖ / ‖f_m‖ [%] only in
        contact (‖f_m‖ ≥ ``contact_N``; in free space it would be sensor noise over nothing:
        drawn as points, so free space stays empty); the JND line (``JND_PCT``)."""
        if not self.enabled or not self._scalar_due(t_s):
            return
        fr, fm = np.ravel(f_rendered_N), np.ravel(f_measured_N)
        err = (float(fr[0] - fm[0]), float(fr[1] - fm[1]), float(fr[2] - fm[2]))
        f_norm = math.sqrt(float(fm[0]) ** 2 + float(fm[1]) ** 2 + float(fm[2]) ** 2)
        self.scalar(t_s, "force/error_N", err)
        if f_norm >= contact_N:
            err_norm = math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
            self.scalar(t_s, "force/error_pct", 100.0 * err_norm / f_norm)
        self.scalar(t_s, "force/jnd_pct", JND_PCT)

    def _new_series(self, full: str, width: int) -> _Series:
        s = _Series(width=max(int(width), 1), capacity=self._capacity)
        self._series[full] = s
        rr = self._rr
        style: Any
        if full.endswith("jnd_pct"):
            style = rr.SeriesLines(names=[jnd_label()], colors=[(235, 235, 235)], widths=[2.0])
        elif full.endswith("error_pct"):
            style = rr.SeriesPoints(
                names=["‖error‖ / ‖measured‖"], colors=[(255, 90, 140)], marker_sizes=[1.5]
            )
        elif s.width == 3:
            style = rr.SeriesLines(
                names=[f"{full.rsplit('/', 1)[-1]} {a}" for a in AXIS_NAMES],
                colors=list(AXIS_COLORS),
            )
        else:
            style = rr.SeriesLines(names=[f"{self.role} {full.rsplit('/', 1)[-1]}"] * s.width)
        self.rec.log(full, style, static=True)
        return s

    def _queue_flush(self) -> None:
        """Take the buffered data now (copies) and queue one send job per entity."""
        for full, s in self._series.items():
            if s.n == 0:
                continue
            t, vals, width = s.t[: s.n].copy(), s.v[: s.n].copy(), s.width
            s.n = 0
            self._jobs.append(partial(self._send_series, full, t, vals, width))
        if self._joint_t:
            times, q = np.asarray(self._joint_t), np.stack(self._joint_q)
            self._joint_t.clear()
            self._joint_q.clear()
            for i, name in enumerate(PANDA_ARM_JOINTS):
                self._jobs.append(partial(self._send_joint, name, times, q[:, i]))
        for full, (kind, ts, a, b) in self._tracks.items():
            if ts:
                job = (kind, np.asarray(ts), np.stack(a), np.stack(b))
                ts.clear()
                a.clear()
                b.clear()
                self._jobs.append(partial(self._send_track, full, *job))
        self._jobs.reverse()  # popped from the end: in order

    def flush_step(self) -> bool:
        """Run one queued send job (a tick's slack); False when none is pending."""
        if not self._jobs:
            return False
        self._jobs.pop()()
        return True

    def _send_series(
        self, full: str, t: npt.NDArray[np.float64], vals: npt.NDArray[np.float64], width: int
    ) -> None:
        finite = np.isfinite(vals).all(axis=1)
        if not finite.all():  # e.g. no delay sample yet: leave a gap, never a NaN
            t, vals = t[finite], vals[finite]
            if t.size == 0:
                return
        rr = self._rr
        times = rr.TimeColumn(TIMELINE, duration=t)
        if width == 1:
            cols = rr.Scalars.columns(scalars=vals[:, 0].copy())
        else:
            cols = rr.Scalars.columns(scalars=vals.ravel().copy()).partition(np.full(len(t), width))
        self.rec.send_columns(full, indexes=[times], columns=cols)

    def _send_joint(
        self, name: str, t: npt.NDArray[np.float64], q: npt.NDArray[np.float64]
    ) -> None:
        times = self._rr.TimeColumn(TIMELINE, duration=t)
        cols = self._urdf.get_joint_by_name(name).compute_transform_columns(q.tolist(), clamp=False)
        self.rec.send_columns(f"{ROBOT_TF}/{name}", indexes=[times], columns=cols)

    def _send_track(self, full: str, kind: str, ts: Any, a: Any, b: Any) -> None:
        rr = self._rr
        times = rr.TimeColumn(TIMELINE, duration=ts)
        if kind == "pose":
            cols = rr.Transform3D.columns(translation=a, quaternion=b)
        else:
            cols = rr.Arrows3D.columns(origins=a, vectors=b)
        self.rec.send_columns(full, indexes=[times], columns=cols)

    def flush(self) -> None:
        """Send all buffered scalars and joint states (``send_columns``), queued jobs first."""
        if not self.enabled:
            return
        while self.flush_step():
            pass
        rr = self._rr
        last_t: npt.NDArray[np.float64] | None = None
        times: Any = None
        for full, s in self._series.items():
            if s.n == 0:
                continue
            t = s.t[: s.n]
            vals = s.v[: s.n]
            finite = np.isfinite(vals).all(axis=1)
            if not finite.all():  # e.g. no delay sample yet: leave a gap, never a NaN
                t, vals = t[finite], vals[finite]
                if t.size == 0:
                    s.n = 0
                    continue
            if last_t is None or last_t.shape != t.shape or not np.array_equal(last_t, t):
                last_t = t.copy()  # series logged on the same ticks share one index column
                times = rr.TimeColumn(TIMELINE, duration=last_t)
            if s.width == 1:
                cols = rr.Scalars.columns(scalars=vals[:, 0].copy())
            else:
                cols = rr.Scalars.columns(scalars=vals.ravel().copy()).partition(
                    np.full(len(t), s.width)
                )
            self.rec.send_columns(full, indexes=[times], columns=cols)
            s.n = 0
        self._flush_joints()
        self._flush_tracks()

    def close(self) -> None:
        """Flush everything, then disconnect the sinks (file finalised). Idempotent."""
        if not self.enabled or self._closed:
            return
        self._closed = True
        self.flush()
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> VizLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
