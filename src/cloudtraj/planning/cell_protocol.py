"""What planning needs of a cell: :class:`PlanningCell`, a structural type.

Planning (``plan``, :class:`~cloudtraj.planning.problem.PlanProblem`,
:func:`~cloudtraj.planning.verify.verify`) uses exactly these members of a cell, and
nothing else. :class:`~cloudtraj.workcell.cell.Workcell` has them all; another kind of
cell (several robots, a cell built in code) is plannable as soon as it has them too.
Frames: the robot base frame for via-points and lead points, the cell frame for
``base``, collision poses and TCP positions; units m and rad.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # annotations only: no import of the layers below at run time
    from cloudtraj.geometry.collision import CollisionModel
    from cloudtraj.robot.model import Robot
    from cloudtraj.workcell.cell import CellCheck, Station

__all__ = ["PlanningCell"]

Array = NDArray[np.float64]


class PlanningCell(Protocol):
    """The members of a cell that planning uses (about 14; see the module)."""

    @property
    def name(self) -> str:
        """The cell's name (reported in results)."""

    @property
    def robot(self) -> Robot:
        """The robot, with the tool's load as its payload and gravity in its base frame."""

    @property
    def base(self) -> Array:
        """(4, 4) float: the robot base in the cell frame."""

    @property
    def margin(self) -> float:
        """m: the clearance margin; closer than this is a collision."""

    @property
    def stations(self) -> Mapping[str, Station]:
        """The stations by name."""

    @property
    def body_frames(self) -> Sequence[int]:
        """Index into ``robot.link_frames`` of each collision body (links, then tool)."""

    @property
    def collision_model(self) -> CollisionModel:
        """The collision model of the bodies (in ``body_frames`` order) and obstacles."""

    def check(
        self, q: ArrayLike, precise: bool = True, *, exact: bool = True, names: bool = True
    ) -> CellCheck:
        """Collision and clearance of configurations q (N, n), rad."""

    def flange_from_lead(self, lead_xyz: Any, R_flange: Any, lead: str = "wrist") -> Array:
        """Flange poses (..., 4, 4), base frame, that put the lead point at lead_xyz (..., 3)."""

    def lead_point(self, q: Any, lead: str = "wrist") -> Array:
        """Lead point positions (..., 3), m, robot base frame, for q (..., n)."""

    def tcp_positions(self, q: Any) -> Array:
        """TCP positions (..., 3), m, cell frame, for q (..., n)."""

    def station_q(self, name: str, q_ref: Any = None) -> Array:
        """The joints (n,) rad at a station."""

    def station_reachable(self, name: str) -> bool:
        """Whether the robot reaches the station within its joint bounds."""


if TYPE_CHECKING:  # mypy proves that a Workcell is a PlanningCell
    from cloudtraj.workcell.cell import Workcell

    def _workcell_is_a_planning_cell(cell: Workcell) -> PlanningCell:
        return cell
