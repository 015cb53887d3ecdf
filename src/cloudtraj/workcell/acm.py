"""The allowed-contact matrix: which pairs of the robot's own bodies are not checked.

Built the way MoveIt's setup assistant builds its allowed collision matrix, from the
chain and from seeded random configurations, with one change made for soundness.

The bodies are the robot's base, its links 1..n and the tool, in chain order, each only
if it has geometry. A pair is *allowed* (never checked) when

* it is **adjacent**: consecutive in the chain among the bodies with geometry (a link
  without geometry is skipped, so its neighbours become adjacent), as the joint between
  them makes their simplified shapes touch by construction; or
* it is **always in contact**: closer than the margin (point-to-point) in at least
  ``always`` (default 95 %, MoveIt's threshold) of ``n_samples`` configurations drawn
  uniformly within the joint bounds. Such shapes overlap by construction (the elbow
  housing nested in the lower arm's fork, for instance); checking them would make every
  configuration a collision.

MoveIt also allows the pairs that are *never* in contact in the samples. That rule is not
sound: a pair that comes close only in a corner of the joint space that the samples
missed would never be checked. Here such pairs stay checked. They are reported
(``never``: their boxes, grown by the margin and ``band``, never overlapped in a sample)
but cost nothing measurable, as the broad phase dismisses them (demo cell: 4 such pairs;
the planner's evaluations per second, CPU time on a final GA population, 1,930-1,960/s
with them and 1,890-1,960/s without). Pairs of the base and a link are checked against
the base as an obstacle.

Contact is judged as the collision model judges it: point distance below the margin
plus the pair's inflation for sampling (``link_covering``, ``tool_covering``). Cost: about
a second for 2,000 samples (the boxes of eq. 6.6 first, exact KD-tree distances only for
pairs whose boxes overlap in enough samples, with early exits both ways).

The cell file can override the result (``collision.allowed_contacts`` and
``collision.check_contacts``, see :class:`cloudtraj.workcell.cell.Workcell`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from cloudtraj.geometry.collision import inflation

__all__ = ["ContactMatrix", "allowed_contacts"]

Pair = tuple[str, str]


@dataclass(frozen=True)
class ContactMatrix:
    """Which pairs of the robot's own bodies are checked.

    Attributes
    ----------
    names : tuple of str
        The bodies with geometry in chain order: base, links, tool.
    allowed : dict of (str, str) -> str
        The pairs not checked, each (earlier, later in ``names``) with its reason.
    checked : tuple of (str, str)
        Every other pair of ``names``, in chain order.
    never : tuple of (str, str)
        Checked pairs whose boxes (grown by margin + band) never overlapped in a sample
        (informative; they stay checked).
    contact_fraction : dict of (str, str) -> float
        Fraction of the samples in contact, for the pairs that were tested exactly.
    n_samples : int
    seed : int
    """

    names: tuple[str, ...]
    allowed: dict[Pair, str]
    checked: tuple[Pair, ...]
    never: tuple[Pair, ...] = ()
    contact_fraction: dict[Pair, float] = field(default_factory=dict)
    n_samples: int = 0
    seed: int = 0

    def key(self, a: str, b: str) -> Pair:
        """The pair (a, b) in chain order (as used in ``allowed``)."""
        ia, ib = self.names.index(a), self.names.index(b)
        return (a, b) if ia <= ib else (b, a)

    def is_allowed(self, a: str, b: str) -> bool:
        """Whether contact between bodies a and b is allowed (not checked)."""
        return self.key(a, b) in self.allowed


def allowed_contacts(
    robot: Any,
    link_clouds: list[Any],
    tool_name: str,
    tool_cloud: Any,
    margin: float,
    *,
    seed: int = 0,
    n_samples: int = 2000,
    always: float = 0.95,
    band: float = 0.05,
    link_covering: Any = None,
    tool_covering: Any = None,
) -> ContactMatrix:
    """Derive the allowed-contact pairs of a robot and its tool (see the module docstring).

    Parameters
    ----------
    robot : Robot
        Gives ``n_joints``, ``link_names``, ``limits`` and ``link_frames``.
    link_clouds : list (n + 1) of PointCloud or None
        The base and every link, each in its own link frame (None: no geometry).
    tool_name : str
    tool_cloud : PointCloud or None
        The tool in the flange frame.
    margin : float, m
        Contact means closer than this (point to point).
    seed : int
        Seed of the sampled configurations (the result is deterministic).
    n_samples : int
        Configurations drawn uniformly within the joint position bounds.
    always : float
        Fraction of the samples in contact from which a pair counts as always in contact.
    band : float, m
        Safety band of the "never" report.
    link_covering : list (n + 1) of (float, float), m, optional
        The sampling covering ``(linear, planar)`` of each link cloud, and
        ``tool_covering`` of the tool's (default 0): contact then means a point distance
        below the margin plus the pair's inflation, as in
        :class:`~cloudtraj.geometry.collision.CollisionModel`.

    Returns
    -------
    ContactMatrix
    """
    n = robot.n_joints
    clouds: list[tuple[str, int, Any]] = []  # name, frame, cloud
    for k in range(n + 1):
        if link_clouds[k] is not None:
            clouds.append((robot.link_names[k], k, link_clouds[k]))
    if tool_cloud is not None:
        clouds.append((tool_name, n + 1, tool_cloud))
    items = [(a, k, np.asarray(c.points)) for a, k, c in clouds]
    zero = (0.0, 0.0)
    cover = [
        (tool_covering or zero) if k == n + 1 else (link_covering[k] if link_covering else zero)
        for _, k, _ in clouds
    ]
    names = tuple(it[0] for it in items)
    allowed: dict[Pair, str] = {}
    for i in range(len(items) - 1):
        allowed[(names[i], names[i + 1])] = "adjacent"
    cand = [(i, j) for i in range(len(items)) for j in range(i + 2, len(items))]
    rng = np.random.default_rng(seed)
    lo, hi = robot.limits.lower, robot.limits.upper
    Q = lo + (hi - lo) * rng.random((n_samples, n))
    F = robot.link_frames(Q, which=[it[1] for it in items])  # (S, m, 4, 4), base frame
    # world boxes of every body in every sample, from its convex-hull vertices
    boxes = np.empty((len(items), n_samples, 2, 3))
    for b, (_, _, cloud) in enumerate(clouds):
        H = np.asarray(cloud.convex_hull_vertices())
        W = np.einsum("sij,hj->shi", F[:, b, :3, :3], H) + F[:, b, None, :3, 3]
        boxes[b, :, 0] = W.min(axis=1)
        boxes[b, :, 1] = W.max(axis=1)
    trees: dict[int, cKDTree] = {}
    never: list[Pair] = []
    frac: dict[Pair, float] = {}
    need = int(np.ceil(always * n_samples - 1e-9))
    for i, j in cand:
        pair = (names[i], names[j])
        thr = margin + inflation(cover[i], cover[j], margin)  # contact: point distance < thr
        gap = np.maximum(boxes[i, :, 0] - boxes[j, :, 1], boxes[j, :, 0] - boxes[i, :, 1])
        sep = gap.max(axis=1)  # > g: the boxes are more than g apart along some axis
        if np.all(sep >= thr + band):
            never.append(pair)
        near = np.flatnonzero(sep < thr)
        if len(near) < need:
            continue  # clear in more than 1 - always of the samples by the boxes alone
        # exact: the smaller body's points in the larger body's frame vs its KD-tree
        s, t = (i, j) if len(items[i][2]) <= len(items[j][2]) else (j, i)
        if t not in trees:
            trees[t] = cKDTree(items[t][2])
        tree, P = trees[t], items[s][2]
        hits = 0
        witness = np.zeros(0, dtype=np.int64)  # points in contact in the last full query
        for c, row in enumerate(near.tolist()):
            if hits >= need or hits + (len(near) - c) < need:
                break
            M = np.linalg.solve(F[row, t], F[row, s])  # the source frame in the target's
            R, v = M[:3, :3].T, M[:3, 3]
            if len(witness) and tree.query(P[witness] @ R + v)[0].min() < thr:
                hits += 1
                continue
            d, _ = tree.query(P @ R + v, distance_upper_bound=thr)
            if d.min() < thr:
                hits += 1
                witness = np.flatnonzero(d < thr)
        frac[pair] = hits / n_samples
        if hits >= need:
            allowed[pair] = (
                f"always in contact (closer than the margin in at least {always:.0%} of "
                f"{n_samples} samples)"
            )
    checked = tuple((names[i], names[j]) for i, j in cand if (names[i], names[j]) not in allowed)
    return ContactMatrix(
        names=names,
        allowed=allowed,
        checked=checked,
        never=tuple(p for p in never if p not in allowed),
        contact_fraction=frac,
        n_samples=n_samples,
        seed=seed,
    )
