"""Batched collision checking of moving point-cloud bodies against static obstacles.

Two phases, both vectorised over configurations in one compiled (numba) kernel:

* **Broad phase** (the chapter's eq. 6.6): body *k* and machine *j* collide when their
  axis-aligned bounding boxes overlap along x AND y AND z,
  ``overlap_x = (M_min - margin <= R_max) and (M_max + margin >= R_min)`` (target box
  grown by ``margin``). The box of a rigidly moved cloud equals the box of its moved
  convex-hull vertices, so only those are transformed.
* **Precise phase**: minimum point-to-point distance, by branch and bound. Each target
  (an obstacle in the world frame, or a body used as the second member of a self pair,
  in its own frame) carries a grid of *exact* node distances to its points (nodes
  ``resolution`` apart, covering its box grown by ``max_distance`` and a little more) and
  its points bucketed per grid cell. Each source body carries a binary tree of bounding
  spheres, descended nearest child first. For a point or sphere centre ``q`` with nearest
  node ``g``, ``d(g) - |q - g| <= d(q) <= d(g) + |q - g|`` (distance is 1-Lipschitz),
  which bounds whole spheres from below and points from above. A leaf sphere or a point
  that this bound does not clear gets the best of the same bounds from the 8 nodes around
  it (tighter, as a node on the far side of q from the points loses little) before it is
  opened; points that may still be closer than ``margin + tolerance`` get exact distances
  from the bucketed points.

**Sampled surfaces.** A cloud sampled from a box, cylinder or mesh misses the true surface
between its points. Each cloud may carry its covering ``(linear, planar)``
(``body_covering``, ``obstacle_covering``; from ``PointCloud.box_covering`` and the like):
``planar`` bounds the distance from a surface point to a sample in the same face (or
edge) of a convex part, ``linear`` any other gap (a cylinder's to its inscribed prism, a
mesh's covering radius). Two parts at true distance ``d`` have samples at most
``sqrt(d^2 + P^2) + l`` apart, ``P = hypot(planar_a, planar_b)``, ``l = linear_a +
linear_b`` (from the closest points, step to a sample in the face of one, project it
onto the other, step to a sample there: both steps are perpendicular to the gap), so
``d >= sqrt((point distance - l)^2 - P^2)``. That bound is at least the margin exactly
when the point distance is at least ``margin + inflation_p`` with the constant
``inflation_p = l + sqrt(margin^2 + P^2) - margin``, and above that it grows at
least as fast as the point distance. So pair p's point distance is lowered by
``inflation_p`` everywhere (as a sweep is): the verdicts are sound for the true surfaces,
and every clearance of at least the margin is a lower bound of the true surface
distance, at most ``l + P`` below it (below the margin it ranks contacts but bounds
nothing). Being a constant shift it keeps the clearance 1-Lipschitz in the motion, so
sweeps and :meth:`CollisionModel.motion_deltas` proofs stay valid. Scanned clouds are
their own surface (covering 0).

Guarantees of :meth:`CollisionModel.check` (and of :meth:`CollisionModel.query`) with
``precise=True`` (``d*`` is the minimum
over the checked pairs of the point-to-point distance less the pair's inflation, ``tol`` is
:attr:`CollisionModel.tolerance` = ``sqrt(3) * resolution`` plus 2 micrometres):

* ``collision[i] == (d* < margin)`` exactly: a collision is never missed nor invented;
* if ``d* < margin + tol`` then ``clearance_m[i] == d*`` (exact, float64);
* otherwise ``min(d*, max_distance) <= clearance_m[i] <= min(d*, max_distance) + tol``;
  clearance is capped at ``max_distance`` (a value of ``max_distance`` means "at least
  about that far").

The package: :mod:`.model` (:class:`CollisionModel`, :class:`CollisionReport`, the
planner's :class:`Query`), :mod:`.build` (grids, sphere trees, buckets, inflation, the
grids' memory bound) and :mod:`.kernels` (the compiled kernels and their tables).
"""

from cloudtraj.geometry.collision.build import GRID_BYTES_PER_NODE, inflation, max_grid_bytes
from cloudtraj.geometry.collision.model import CollisionModel, CollisionReport, Query

__all__ = [
    "GRID_BYTES_PER_NODE",
    "CollisionModel",
    "CollisionReport",
    "Query",
    "inflation",
    "max_grid_bytes",
]
