"""A synthetic laser scan of the demo cell, made by code, with the truth of every point.

The scene, in the cell frame (the robot base frame of ``demo_cell.yaml``): the surfaces of
the four machines' boxes (their bottoms on the floor unseen), a floor around them, two
fence walls, a cable tray on two posts, and the robot with its gripper at a known
configuration. Every point gets 2 mm Gaussian noise; 1 % of the points are outliers spread
uniformly over the scene's box. With ``close=True`` two more: a fence panel (2 m high,
5 cm thick, 4 m long) standing 5 cm behind M3's back, and a wall (3 m high, 3 m long,
scanned on its one face) 10 cm beside M1. The scan is then moved into a scanner frame (turned and
shifted away from the cell frame) and written in millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

import cloudtraj
from cloudtraj import Robot
from cloudtraj.workcell.cell import pose_matrix

FLOOR, ROBOT, OUTLIER = 0, 1, 2
MACHINE0 = 10  # machine i of the demo file: MACHINE0 + i
FENCE_A, FENCE_B, TRAY = 20, 21, 22
#: of ``make_scan(..., close=True)``: a fence 5 cm behind M3, a wall 10 cm beside M1
FENCE_C, WALL = 23, 24
#: the robot's configuration during the scan: turned to the free sector between M3 and M4
Q_SCAN = np.array([1.05, -0.3, 0.3, 0.0, 0.5, 0.0])
#: the scanner frame's pose in the cell frame is inv(T_SCAN_CELL); the robot base pose in
#: the scan frame (what ``--base`` gets) is T_SCAN_CELL: x, y, z m, roll, pitch, yaw deg
BASE_IN_SCAN = (1.2, -0.7, 0.0, 0.0, 0.0, 30.0)


@dataclass(frozen=True)
class SyntheticScan:
    """points (N, 3) in the scan frame, in ``unit`` m per unit; labels (N,) int (above);
    machine_boxes: per demo machine, its (2, 3) truth bounding box in the cell frame, m;
    names: the demo machines' names."""

    points: np.ndarray
    labels: np.ndarray
    machine_boxes: list[np.ndarray]
    names: list[str]
    unit: float

    def cell_points(self) -> np.ndarray:
        """The points in the cell frame, m."""
        T = np.linalg.inv(pose_matrix(BASE_IN_SCAN[:3], BASE_IN_SCAN[3:]))
        p = self.points * self.unit
        return p @ T[:3, :3].T + T[:3, 3]


def _demo_spec() -> dict:
    path = Path(cloudtraj.__file__).parent / "workcell" / "data" / "demo_cell.yaml"
    return yaml.safe_load(path.read_text())


def _box_faces(size, T, skip_floor: bool):
    """(area, origin, u, v) of each visible face of a box of ``size`` at pose ``T``."""
    h = np.asarray(size, dtype=float) / 2
    faces = []
    for ax in range(3):
        for s in (-1.0, 1.0):
            a, b = [i for i in range(3) if i != ax]
            c = np.zeros(3)
            c[ax] = s * h[ax]
            o = c.copy()
            o[a] -= h[a]
            o[b] -= h[b]
            u = np.zeros(3)
            u[a] = 2 * h[a]
            v = np.zeros(3)
            v[b] = 2 * h[b]
            wo = T[:3, :3] @ o + T[:3, 3]
            wu, wv = T[:3, :3] @ u, T[:3, :3] @ v
            normal = T[:3, :3][:, ax] * s
            if skip_floor and normal[2] < -0.99 and (T[:3, :3] @ c + T[:3, 3])[2] < 0.01:
                continue  # a bottom face resting on the floor: no scanner sees it
            faces.append((4 * h[a] * h[b], wo, wu, wv))
    return faces


def _sample_faces(faces, n, rng):
    areas = np.array([f[0] for f in faces])
    k = rng.multinomial(n, areas / areas.sum())
    out = []
    for (_, o, u, v), m in zip(faces, k, strict=True):
        st = rng.random((m, 2))
        out.append(o + st[:, :1] * u + st[:, 1:] * v)
    return np.concatenate(out) if out else np.zeros((0, 3))


def _cylinder(radius, length, T, n, rng):
    """Points on a closed cylinder (axis local z) at pose T."""
    side = 2 * np.pi * radius * length
    cap = np.pi * radius**2
    k = rng.multinomial(n, np.array([side, cap, cap]) / (side + 2 * cap))
    th = rng.random(k[0]) * 2 * np.pi
    zz = (rng.random(k[0]) - 0.5) * length
    pts = [np.stack([radius * np.cos(th), radius * np.sin(th), zz], 1)]
    for m, z in ((k[1], -length / 2), (k[2], length / 2)):
        r = radius * np.sqrt(rng.random(m))
        t = rng.random(m) * 2 * np.pi
        pts.append(np.stack([r * np.cos(t), r * np.sin(t), np.full(m, z)], 1))
    p = np.concatenate(pts)
    return p @ T[:3, :3].T + T[:3, 3]


def _axis_pose(T, axis):
    """T with its local z turned onto ``axis`` (x, y or z)."""
    R = {"x": pose_matrix([0, 0, 0], [0, 90, 0]), "y": pose_matrix([0, 0, 0], [-90, 0, 0])}
    return T @ R[axis] if axis in R else T


def _machine_frame(spec: dict, name: str) -> np.ndarray:
    m = next(m for m in spec["machines"] if m["name"] == name)
    return pose_matrix(m["pose"].get("xyz", [0, 0, 0]), m["pose"].get("rpy_deg", [0, 0, 0]))


def close_walls(
    spec: dict, fence_gap: float = 0.05, wall_gap: float = 0.10
) -> tuple[list, list, list]:
    """The faces of the fence behind M3 and of the wall beside M1 (``close=True``), and the
    footprints (centre xy, unit direction, half length) cut out of the floor under them;
    ``fence_gap``, ``wall_gap``: m between them and the machine."""
    P3 = _machine_frame(spec, "M3")  # M3's back is its local y = -1.4 (the tank's far side)
    yc = -1.4 - fence_gap - 0.025
    fence = _box_faces((4.0, 0.05, 2.0), P3 @ pose_matrix([0.0, yc, 1.0]), True)
    P1 = _machine_frame(spec, "M1")  # M1's side is its local x = -0.65 (the body's)
    o = P1[:3, :3] @ np.array([-0.65 - wall_gap, -2.0, 0.0]) + P1[:3, 3]
    u = P1[:3, :3] @ np.array([0.0, 3.0, 0.0])  # local y from -2.0 to 1.0
    wall = [(3.0 * 3.0, o, u, np.array([0.0, 0.0, 3.0]))]  # its one face, towards M1
    foot = [
        ((P3 @ [0.0, yc, 0.0, 1.0])[:2], P3[:2, 0], 2.0),
        ((o + u / 2)[:2], u[:2] / np.linalg.norm(u[:2]), 1.5),
    ]
    return fence, wall, foot


def make_scan(
    n_points: int = 5_000_000,
    seed: int = 7,
    unit: float = 0.001,
    close: bool = False,
    gaps: tuple[float, float] = (0.05, 0.10),
) -> SyntheticScan:
    """The synthetic scan of about ``n_points`` points (see the module docstring);
    ``gaps``: m, of the close fence and wall to their machines."""
    rng = np.random.default_rng(seed)
    spec = _demo_spec()
    # every surface as faces of boxes (robot cylinders apart), with its label
    surfaces: list[tuple[int, list]] = []
    boxes = []
    for i, m in enumerate(spec["machines"]):
        P = pose_matrix(m["pose"].get("xyz", [0, 0, 0]), m["pose"].get("rpy_deg", [0, 0, 0]))
        faces, corners = [], []
        for part in m["geometry"]:
            b = part["box"]
            bp = b["pose"]
            T = P @ pose_matrix(bp.get("xyz", [0, 0, 0]), bp.get("rpy_deg", [0, 0, 0]))
            faces += _box_faces(b["size"], T, skip_floor=True)
            h = np.asarray(b["size"]) / 2
            cc = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
            corners.append(cc @ T[:3, :3].T + T[:3, 3])
        allc = np.concatenate(corners)
        boxes.append(np.stack([allc.min(0), allc.max(0)]))
        surfaces.append((MACHINE0 + i, faces))
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    fa_x, fb_y, tray_y = lo[0] - 0.6, hi[1] + 0.6, lo[1] - 0.5
    surfaces.append((FENCE_A, _box_faces((0.05, 5.0, 2.0), pose_matrix([fa_x, 0.3, 1.0]), True)))
    surfaces.append((FENCE_B, _box_faces((5.0, 0.05, 2.0), pose_matrix([0.3, fb_y, 1.0]), True)))
    tray = _box_faces((3.0, 0.3, 0.1), pose_matrix([0.0, tray_y, 2.4]), False)
    for x in (-1.3, 1.3):
        tray += _box_faces((0.05, 0.05, 2.35), pose_matrix([x, tray_y, 1.175]), True)
    surfaces.append((TRAY, tray))
    feet: list = []
    if close:
        fence_c, wall, feet = close_walls(spec, *gaps)
        surfaces.append((FENCE_C, fence_c))
        surfaces.append((WALL, wall))
    # the floor, out to the fences, without the footprints of what stands on it
    x0, x1, y0, y1 = fa_x - 0.3, hi[0] + 0.8, tray_y - 0.8, fb_y + 0.3
    floor_area = (x1 - x0) * (y1 - y0)
    # the robot and its tool at Q_SCAN
    robot = Robot.irb6640()
    frames = robot.link_frames(Q_SCAN)
    robot_faces, robot_cyl = [], []
    for k, shapes in enumerate(robot.shapes):
        for sh in shapes:
            T = frames[k] @ np.asarray(sh.pose)
            if sh.kind == "box":
                robot_faces += _box_faces(sh.size, T, skip_floor=True)
            else:
                robot_cyl.append((sh.size[0], sh.size[1], T))
    F = frames[robot.n_joints + 1]
    for part in spec["tool"]["geometry"]:
        if "box" in part:
            b = part["box"]
            robot_faces += _box_faces(b["size"], F @ pose_matrix(b["pose"]["xyz"]), False)
        else:
            c = part["cylinder"]
            T = _axis_pose(F @ pose_matrix(c["pose"]["xyz"]), c.get("axis", "z"))
            robot_cyl.append((c["radius"], c["length"], T))
    surfaces.append((ROBOT, robot_faces))
    area = {lab: sum(f[0] for f in faces) for lab, faces in surfaces}
    cyl_area = [2 * np.pi * r * (r + L) for r, L, _ in robot_cyl]
    total_area = sum(area.values()) + sum(cyl_area) + floor_area
    n_out = int(0.01 * n_points)
    density = (n_points - n_out) / total_area
    pts, labs = [], []
    for lab, faces in surfaces:
        p = _sample_faces(faces, int(area[lab] * density), rng)
        pts.append(p)
        labs.append(np.full(len(p), lab))
    for (r, L, T), a in zip(robot_cyl, cyl_area, strict=True):
        p = _cylinder(r, L, T, int(a * density), rng)
        pts.append(p)
        labs.append(np.full(len(p), ROBOT))
    nf = int(floor_area * density * 1.15)  # the footprints are cut out below
    fl = np.column_stack([rng.uniform(x0, x1, nf), rng.uniform(y0, y1, nf), np.zeros(nf)])
    covered = np.zeros(len(fl), dtype=bool)
    for b in boxes:  # machine footprints (boxes on the floor), slightly generous
        covered |= np.all((fl[:, :2] >= b[0, :2]) & (fl[:, :2] <= b[1, :2]), axis=1)
    covered |= np.hypot(fl[:, 0], fl[:, 1]) < 0.45
    covered |= np.abs(fl[:, 0] - fa_x) < 0.03  # under the fences and the tray's posts
    covered |= np.abs(fl[:, 1] - fb_y) < 0.03
    for x in (-1.3, 1.3):
        covered |= (np.abs(fl[:, 0] - x) < 0.03) & (np.abs(fl[:, 1] - tray_y) < 0.03)
    for c, t, half in feet:  # under the close fence and wall
        r = fl[:, :2] - c
        along = r @ t
        across = r @ np.array([-t[1], t[0]])
        covered |= (np.abs(along) <= half) & (np.abs(across) < 0.03)
    fl = fl[~covered]
    pts.append(fl)
    labs.append(np.full(len(fl), FLOOR))
    P = np.concatenate(pts)
    L_ = np.concatenate(labs)
    P = P + rng.normal(0.0, 0.002, P.shape)
    slo, shi = P.min(0) - 0.2, P.max(0) + 0.2
    out = rng.uniform(slo, shi, (n_out, 3))
    P = np.concatenate([P, out])
    L_ = np.concatenate([L_, np.full(n_out, OUTLIER)])
    perm = rng.permutation(len(P))
    P, L_ = P[perm], L_[perm]
    T = pose_matrix(BASE_IN_SCAN[:3], BASE_IN_SCAN[3:])  # cell -> scan
    S = P @ T[:3, :3].T + T[:3, 3]
    return SyntheticScan(S / unit, L_, boxes, [m["name"] for m in spec["machines"]], unit)


def write_ply(path: Path, points: np.ndarray) -> None:
    """A binary little-endian PLY of float32 x, y, z."""
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    ).encode()
    with open(path, "wb") as f:
        f.write(head)
        f.write(np.ascontiguousarray(points, dtype="<f4").tobytes())
