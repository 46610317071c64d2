"""Drawing ``Frame``s with viser: the scene nodes of the live 3D view.

``SceneDrawer`` owns every viser scene node under ``/world`` — walls, robot, goal,
pedestrians with velocity arrows and predictions, the force arrows on the robot, the
path and the field-arrow grid (``nav_core.field.force_field`` on ``field_grid``) —
and redraws them from one ``Frame`` on the view thread. The layer names, colours of
the field scale and drawing sizes live here; what a frame holds is ``app.view.scene``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from app.common.palette import FORCE_COLORS
from app.view.scene import PED_HEIGHT, PED_RADIUS, ROBOT_SIZE, Frame, prediction_horizon
from nav_core.params import Params, Variant

FIELD_LOW = (150, 150, 150)    # grey: weak field
FIELD_HIGH = (255, 127, 14)    # orange: strong field (log scale, saturating at 10⁴ N)
LAYERS = ("field", "forces", "peds", "predictions", "path", "walls")
# What tells the variants apart to an onlooker: the field's shape and magnitude (TSFM's
# ~10⁵ N against SFM's ~10² N), the force arrows, the predictive variants' horizons.
BLIND_LAYERS = frozenset({"field", "forces", "predictions"})
FORCE_ARROW_MAX = 1.5  # [m] arrow length of a force at saturation (10⁴ N)
PATH_MAX = 2000
WALL_HEIGHT = 0.8  # [m] drawn height of a wall segment
GRID_HALF_EXTENT = 7.0  # [m] field grid around the robot
GRID_RECENTRE = 1.5  # [m] robot travel before the grid window moves


def yaw_wxyz(theta: float) -> tuple[float, float, float, float]:
    return (math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2))


def field_colors(forces: np.ndarray, saturation: float = 1e4) -> np.ndarray:
    """(G, 3) uint8: grey → orange with log |f| (the same scale as the arrow length)."""
    mag = np.linalg.norm(np.nan_to_num(forces, nan=0.0, posinf=0.0, neginf=0.0), axis=-1)
    u = np.clip(np.log1p(mag) / math.log1p(saturation), 0.0, 1.0)[:, None]
    lo, hi = np.array(FIELD_LOW, float), np.array(FIELD_HIGH, float)
    return (lo + (hi - lo) * u).astype(np.uint8)


class SceneDrawer:
    """Owns the viser scene nodes and redraws them from a ``Frame`` (view thread only)."""

    def __init__(self, server, *, grid_spacing: float = 0.3, field_scaling: str = "log") -> None:
        from nav_core.field import SCALINGS

        if field_scaling not in SCALINGS:
            raise ValueError(f"field_scaling: must be one of {SCALINGS}, got {field_scaling!r}")
        self.server = server
        self.scene = server.scene
        self.grid_spacing = grid_spacing
        self.field_scaling = field_scaling
        self.last_field_ms = 0.0
        self.last_field_max = 0.0
        self._walls: np.ndarray | None = None
        self._grid: np.ndarray | None = None
        self._field_handle = None
        self._path: list[tuple[float, float]] = []
        self._grid_centre = np.zeros(2)
        self._last: Frame | None = None
        self._ground_cell = np.zeros(2)
        self.follow = True
        self._wall_boxes: list = []
        self._ped_bodies: list = []
        s = self.scene
        s.set_up_direction("+z")
        # The camera looks ahead of the robot (at the view's origin, see _follow). Set
        # once, before any client connects: changing it later, or moving a client's
        # camera while it connects, left the page rendered washed out.
        cam = server.initial_camera
        cam.position, cam.look_at, cam.up = (1.0, -6.5, 6.5), (2.5, 0.0, 0.0), (0.0, 0.0, 1.0)
        # Everything hangs under /world, which "follow" shifts so the robot stays put on
        # screen. Moving the world, not the cameras: a client's camera is only known to
        # the server through its (lagging) reports, and relative moves on that copy drift.
        self.root = s.add_frame("/world", show_axes=False)
        self.ground = s.add_grid("/world/ground", width=40.0, height=40.0, plane="xy", cell_size=0.5,
                   section_size=1.0, position=(0.0, 0.0, -0.001))
        self.groups = {name: s.add_frame(f"/world/{name}", show_axes=False) for name in LAYERS}
        self._wanted = dict.fromkeys(LAYERS, True)  # as the layer checkboxes say
        self.blind = False
        self.robot = s.add_frame("/world/robot", show_axes=False)
        s.add_box("/world/robot/body", color=(90, 90, 90), dimensions=ROBOT_SIZE,
                  position=(0.0, 0.0, ROBOT_SIZE[2] / 2))
        s.add_arrows("/world/robot/heading", points=np.array([[[0.0, 0, 0.3], [0.6, 0, 0.3]]]),
                     colors=(250, 200, 0), shaft_radius=0.02, head_radius=0.05, head_length=0.12)
        self.goal = s.add_icosphere("/world/goal", radius=0.12, color=FORCE_COLORS["desired"],
                                    visible=False)
        one = np.zeros((1, 2, 3))
        self.forces = {
            kind: s.add_arrows(f"/world/forces/{kind}", points=one, colors=color, shaft_radius=0.03,
                               head_radius=0.07, head_length=0.15, visible=False)
            for kind, color in FORCE_COLORS.items()}
        self.ped_vel = s.add_arrows("/world/peds/velocity", points=one, colors=(120, 60, 160),
                                    shaft_radius=0.025, head_radius=0.06, head_length=0.12,
                                    visible=False)
        self.pred_lines = s.add_line_segments("/world/predictions/lines", points=one,
                                              colors=(120, 60, 160), thickness=0.02,
                                              visible=False)
        self.pred_ghosts = s.add_point_cloud("/world/predictions/ghosts", points=np.zeros((1, 3)),
                                             colors=(170, 120, 210), point_size=0.12,
                                             point_shape="circle", visible=False)
        self.path = s.add_line_segments("/world/path/line", points=one, colors=(235, 180, 0),
                                        thickness=0.05, visible=False)

    # ---- public -----------------------------------------------------------------------
    def set_layer(self, name: str, visible: bool) -> None:
        """Show or hide a layer; a ``BLIND_LAYERS`` one stays hidden while ``blind``."""
        self._wanted[name] = bool(visible)
        self.groups[name].visible = bool(visible) and not (self.blind and name in BLIND_LAYERS)

    def set_blind(self, blind: bool) -> None:
        """Hide (True) what tells the variants apart, whatever the checkboxes say; False
        shows the layers as the checkboxes say again."""
        self.blind = bool(blind)
        for name in LAYERS:
            self.set_layer(name, self._wanted[name])

    def clear_path(self) -> None:
        self._path.clear()
        self.path.visible = False

    def draw(self, frame: Frame, variant: Variant | None, params: Params | None, *,
             field: bool = True, path_xy: np.ndarray | None = None) -> None:
        """Redraw everything from ``frame``; the field only if ``field``. ``path_xy``
        (M, 2) replaces the robot path (replay); else live trial frames extend it."""
        # time.sleep(0) between the parts hands the GIL over: the control loop, waking
        # for its tick, would otherwise wait for the 5 ms switch interval.
        with self.server.atomic():
            self._draw_walls(frame.walls)
            self._update_grid(frame)
            self._follow(frame)
            self.robot.position = (frame.x, frame.y, 0.0)
            self.robot.wxyz = yaw_wxyz(frame.theta)
            if frame.goal is not None:
                self.goal.position = (float(frame.goal[0]), float(frame.goal[1]), 0.12)
                self.goal.visible = True
            time.sleep(0)
            self._draw_peds(frame, prediction_horizon(params))
            time.sleep(0)
            self._draw_forces(frame)
            time.sleep(0)
            if path_xy is not None:
                self._set_path(path_xy)
            else:
                self._draw_path(frame)
            time.sleep(0)
            if field:
                self._draw_field(frame, variant, params)
        self._last = frame

    # ---- parts ------------------------------------------------------------------------
    def _draw_walls(self, walls: np.ndarray) -> None:
        if self._walls is not None and np.array_equal(walls, self._walls):
            return
        self._walls = walls.copy()
        self._grid = None  # the field grid depends on the walls
        for i, (a, b) in enumerate(walls):
            length = max(float(np.hypot(*(b - a))), 1e-3)
            mid = (a + b) / 2
            position = (float(mid[0]), float(mid[1]), WALL_HEIGHT / 2)
            wxyz = yaw_wxyz(float(np.arctan2(*(b - a)[::-1])))
            if i < len(self._wall_boxes):
                box = self._wall_boxes[i]
                box.dimensions = (length, 0.06, WALL_HEIGHT)
                box.position, box.wxyz, box.visible = position, wxyz, True
            else:
                self._wall_boxes.append(self.scene.add_box(
                    f"/world/walls/{i}", color=(150, 150, 160), dimensions=(length, 0.06, WALL_HEIGHT),
                    opacity=0.5, position=position, wxyz=wxyz))
        for box in self._wall_boxes[len(walls):]:
            box.visible = False

    def _update_grid(self, frame: Frame) -> None:
        """Re-place the field grid when the walls changed or the robot left its window."""
        from nav_core.field import field_grid

        here = np.array([frame.x, frame.y])
        if self._grid is not None and np.hypot(*(here - self._grid_centre)) < GRID_RECENTRE:
            return
        self._grid_centre = here
        self._grid = field_grid(self._walls, here, spacing=self.grid_spacing, margin=0.15,
                                half_extent=GRID_HALF_EXTENT)
        if self._field_handle is not None:
            self._field_handle.remove()
            self._field_handle = None

    def _follow(self, frame: Frame) -> None:
        """Keep the robot at the origin of the view (and the ground grid under it)."""
        if not self.follow:
            return
        self.root.position = (-frame.x, -frame.y, 0.0)
        cell = np.round(np.array([frame.x, frame.y]))
        if not np.array_equal(cell, self._ground_cell):
            self._ground_cell = cell
            self.ground.position = (float(cell[0]), float(cell[1]), -0.001)

    def _draw_peds(self, frame: Frame, t_h: float) -> None:
        n = len(frame.ped_pos)
        for i in range(n):
            x, y = map(float, frame.ped_pos[i])
            if i < len(self._ped_bodies):
                body = self._ped_bodies[i]
                body.position, body.visible = (x, y, PED_HEIGHT / 2), True
            else:
                self._ped_bodies.append(self.scene.add_cylinder(
                    f"/world/peds/body/{i}", radius=PED_RADIUS, height=PED_HEIGHT, color=(150, 90, 200),
                    position=(x, y, PED_HEIGHT / 2)))
        for body in self._ped_bodies[n:]:
            body.visible = False
        for h in (self.ped_vel, self.pred_lines, self.pred_ghosts):
            h.visible = n > 0
        if not n:
            return
        z_v, z_p = 1.0, 0.02
        p, v = frame.ped_pos, frame.ped_vel
        self.ped_vel.points = np.stack([_z(p, z_v), _z(p + v, z_v)], axis=1)
        self.pred_lines.points = np.stack([_z(p, z_p), _z(p + v * t_h, z_p)], axis=1)
        taus = np.linspace(0.0, t_h, 5)[1:]
        ghosts = p[None, :, :] + taus[:, None, None] * v[None, :, :]
        self.pred_ghosts.points = _z(ghosts.reshape(-1, 2), z_p).astype(np.float32)

    def _draw_forces(self, frame: Frame) -> None:
        from nav_core.field import display_vectors

        if frame.force is None:
            for h in self.forces.values():
                h.visible = False
            return
        none = np.zeros((0, 2))
        rows = {"desired": none if frame.f_des is None else frame.f_des[None],
                "social": none if frame.f_soc is None else frame.f_soc,
                "boundary": none if frame.f_bnd is None else frame.f_bnd,
                "total": frame.force[None]}
        origin = np.array([frame.x, frame.y])
        for kind, f in rows.items():
            h = self.forces[kind]
            if not len(f):
                h.visible = False
                continue
            vec = display_vectors(f, max_len=FORCE_ARROW_MAX, mode="log")
            z = 0.55 if kind == "total" else 0.45
            start = np.repeat(origin[None], len(f), axis=0)
            h.points = np.stack([_z(start, z), _z(start + vec, z)], axis=1)
            h.visible = True

    def _draw_path(self, frame: Frame) -> None:
        if frame.mode != "trial":
            return
        p = (frame.x, frame.y)
        if self._path and np.hypot(p[0] - self._path[-1][0], p[1] - self._path[-1][1]) < 0.02:
            return
        self._path.append(p)
        if len(self._path) > PATH_MAX:
            self._path = self._path[::2]
        self._set_path(np.array(self._path))

    def _set_path(self, xy: np.ndarray) -> None:
        if len(xy) > PATH_MAX:
            xy = xy[:: int(np.ceil(len(xy) / PATH_MAX))]
        if len(xy) < 2:
            self.path.visible = False
            return
        self.path.points = np.stack([_z(xy[:-1], 0.03), _z(xy[1:], 0.03)], axis=1)
        self.path.visible = True

    def _draw_field(self, frame: Frame, variant: Variant | None, params: Params | None) -> None:
        from nav_core.field import display_vectors, force_field

        if variant is None or params is None or self._grid is None or not len(self._grid):
            if self._field_handle is not None:
                self._field_handle.visible = False
            return
        t0 = time.perf_counter()
        f = force_field(self._grid, frame.robot.velocity, frame.ped_pos, frame.ped_vel,
                        frame.walls, params, variant)
        vec = display_vectors(f, max_len=0.95 * self.grid_spacing, mode=self.field_scaling)
        pts = np.stack([_z(self._grid, 0.01), _z(self._grid + vec, 0.01)], axis=1)
        colors = field_colors(f)
        if self._field_handle is None:
            self._field_handle = self.scene.add_arrows(
                "/world/field/arrows", points=pts, colors=colors, shaft_radius=0.018,
                head_radius=0.045, head_length=0.08)
        else:
            self._field_handle.points = pts
            self._field_handle.colors = colors
            self._field_handle.visible = True
        mag = np.linalg.norm(np.nan_to_num(f), axis=-1)
        self.last_field_max = float(mag.max()) if mag.size else 0.0
        self.last_field_ms = 1e3 * (time.perf_counter() - t0)


def _z(xy: np.ndarray, z: float) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.full(len(xy), z)])
