"""The outputs of a pick-and-place cycle (:class:`~cloudtraj.planning.process_cycle.
ProcessCycle`): its RAPID module, its plan files and the summary of its legs.

The RAPID module (:func:`process_rapid`) runs the cycle as planned: an untimed move to
the first station's stand-off, then per station its procedure (the approach ``MoveL`` to
the pick point in the planned time, the gripper's output and its confirmation, the
payload by ``GripLoad``, the dwell, the retract ``MoveL``;
:func:`~cloudtraj.report.export.rapid.to_rapid_cycle` with its ``steps``) and between
stations the planned transfer (timed ``MoveAbsJ`` targets, the last a timed ``MoveJ`` to
the next stand-off). The pick point is the station's robtarget ``p<station>``, the
stand-off ``p<station>_above``, both in the station's machine's work object.

Plan files (:func:`write_process_outputs`): each transfer's ``plan.json`` and
``trajectory.csv`` (``transfers/<k>_<from>_<to>/``, loadable by
:meth:`~cloudtraj.planning.result.PlanResult.load` with the cell it was planned in), each
line's samples (``lines/<station>_<approach|retract>.csv``: t, q, q', q'', q'''), and
``process_cycle.json`` (the route, the status and the legs' figures,
:func:`leg_rows`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cloudtraj._io import atomic_write_text
from cloudtraj.errors import InputError
from cloudtraj.status import Status

if TYPE_CHECKING:
    from cloudtraj.planning.process_cycle import ProcessCycle
    from cloudtraj.report.export.rapid import RapidExport, RapidOptions
    from cloudtraj.workcell.cell import Workcell

__all__ = [
    "LegRow",
    "PROCESS_CYCLE_FORMAT",
    "leg_rows",
    "process_rapid",
    "write_process_outputs",
]

#: the ``format`` of ``process_cycle.json``
PROCESS_CYCLE_FORMAT = "cloudtraj-process-cycle-1"
#: the sampling step of the transfers in the module, s (the export's)
_RAPID_DT = 0.001


@dataclass(frozen=True)
class LegRow:
    """One leg of a cycle as the summary shows it.

    Attributes
    ----------
    leg : str — ``M1 approach``, ``M1 -> M2``, ...
    kind : str — ``approach``, ``retract`` or ``transfer``
    loaded : bool — the part held
    load_kg : float, kg — the load on the flange (the tool, with the part when held)
    time_s : float, s — the planned duration
    torque_ratio : float — the peak over joints and 1 ms samples of the torque's
        envelope / limit (:func:`~cloudtraj.trajectory.envelope.sample_envelope`: a bound
        between the samples too)
    clearance_m : float, m — the least clearance of the 1 ms verification (on a line, of
        the pairs checked: those of the contact allowance left out within its reach)
    feasible : bool
    """

    leg: str
    kind: str
    loaded: bool
    load_kg: float
    time_s: float
    torque_ratio: float
    clearance_m: float
    feasible: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "leg": self.leg,
            "kind": self.kind,
            "loaded": self.loaded,
            "load_kg": round(self.load_kg, 6),
            "time_s": self.time_s,
            "peak_torque_ratio": self.torque_ratio,
            "least_clearance_m": self.clearance_m,
            "feasible": self.feasible,
        }


def leg_rows(cell: Workcell, cyc: ProcessCycle) -> list[LegRow]:
    """The cycle's legs in the order the robot runs them: per station its approach and
    retract, between stations the transfer."""
    empty = float(cell.tool.mass)
    full = empty + (float(cell.part.mass) if cell.part is not None else 0.0)
    rows: list[LegRow] = []
    for i, st in enumerate(cyc.steps):
        for ln in (st.approach, st.retract):
            v = ln.verification
            rows.append(
                LegRow(
                    f"{st.station} {ln.kind}",
                    str(ln.kind),
                    ln.loaded,
                    full if ln.loaded else empty,
                    ln.duration_s,
                    float(np.max(v.torque_ratio)),
                    float(v.min_clearance_m),
                    ln.feasible,
                )  # fmt: skip
            )
        if i < len(cyc.transfers):
            p, loaded = cyc.transfers[i], cyc.loaded[i]
            rows.append(
                LegRow(
                    f"{cyc.route[i]} -> {cyc.route[i + 1]}",
                    "transfer",
                    loaded,
                    full if loaded else empty,
                    float(p.execution_time_s),
                    float(np.max(p.torque_ratio)),
                    float(p.min_clearance_m),
                    p.feasible,
                )  # fmt: skip
            )
    return rows


def _proc_name(text: str, used: set[str]) -> str:
    """A RAPID procedure name of ``text``: its characters RAPID cannot hold as '_', a
    letter first, at most 32 characters, distinct (without case) from ``used``."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", text)
    if not name[:1].isalpha():
        name = "s" + name
    name = name[:32]
    k = 2
    while name.lower() in used:
        name = f"{name[:27]}_{k}"
        k += 1
    used.add(name.lower())
    return name


def process_rapid(
    path: str | Path,
    cell: Workcell,
    cyc: ProcessCycle,
    options: RapidOptions | None = None,
    *,
    write: bool = True,
    simulation_only: Sequence[str] = (),
) -> RapidExport:
    """The RAPID module of a pick-and-place cycle (see the module), written to ``path``
    (with ``write``) and returned.

    Parameters
    ----------
    path : str or Path — the ``.mod`` file
    cell : Workcell — the cell the cycle was planned in (without the part: its tool is the
        gripper alone; :attr:`Workcell.part` is the payload of ``GripLoad``)
    cyc : ProcessCycle
    options : RapidOptions, optional — ``tload`` is set False (the payload is GripLoad's)
    simulation_only : list of str — a cycle that is not feasible, written anyway: see
        :func:`~cloudtraj.report.export.rapid.to_rapid_cycle` (every procedure ``EXIT`` s)

    Raises
    ------
    InputError
        A signal name that is another name of the module, naming the cell file and
        ``stations[i].process.do|di``; as
        :func:`~cloudtraj.report.export.rapid.to_rapid_cycle`.
    """
    from dataclasses import replace

    from cloudtraj.report.export.rapid import (
        RapidLeg,
        RapidOptions,
        RapidStep,
        rapid_station,
        to_rapid_cycle,
    )

    opts = replace(options or RapidOptions(module="PickAndPlace"), tload=False)
    used = {opts.module.lower(), opts.proc.lower()}
    steps: list[RapidStep] = []
    for st in cyc.steps:
        app, ret, pr = st.approach, st.retract, st.process
        q0, q1, q2 = app.q[0], app.q[-1], ret.q[-1]
        standoff = rapid_station(cell, st.station, q0)
        pick = rapid_station(cell, st.station, q1, pick=True)
        assert standoff is not None and pick is not None  # a station of the cell
        same = np.allclose(ret.end, app.start, rtol=0.0, atol=1e-9)
        end = standoff if same else replace(standoff, name=f"{pick.name}_retract")
        if not same:
            end = replace(end, conf=rapid_station(cell, st.station, q2).conf)  # type: ignore[union-attr]
        action = None if pr.action is None else str(pr.action)
        steps.append(
            RapidStep(
                _proc_name(f"{st.station}_{action or 'process'}", used),
                pick,
                standoff,
                end,
                q0,
                q1,
                q2,
                app.duration_s,
                ret.duration_s,
                action=action,
                do=pr.do,
                di=pr.di,
                timeout_s=pr.timeout_s,
                dwell_s=pr.dwell_s,
            )  # fmt: skip
        )
    legs = []
    for i, p in enumerate(cyc.transfers):
        t, smp = p.sampled(_RAPID_DT)
        a, b = cyc.route[i], cyc.route[i + 1]
        legs.append(
            RapidLeg(
                _proc_name(f"{a}_to_{b}", used),
                t,
                smp.q,
                steps[i].retract_end,
                rapid_station(cell, b, smp.q[-1]),
            )  # fmt: skip
        )
    order = list(cell.stations)
    try:
        return to_rapid_cycle(
            path, legs, options=opts, tool=cell.tool, tcp_fk=cell.tcp_positions,
            tcp_pose=lambda q: cell.robot.fk(q) @ cell.tool.tcp, base=cell.base,
            steps=steps, payload=cell.part, tool_point_mass=cell.tool_point_mass, write=write,
            simulation_only=simulation_only,
        )  # fmt: skip
    except InputError as exc:
        m = re.fullmatch(r"steps\[(\d+)\]\.(do|di)", exc.field or "")
        if m is None:
            raise
        name = cyc.route[int(m.group(1))]
        raise InputError(
            exc.reason, file=cell.source or None,
            field=f"stations[{order.index(name)}].process.{m.group(2)}", value=exc.value,
        ) from None  # fmt: skip


def write_process_outputs(
    out: str | Path,
    cell: Workcell,
    cyc: ProcessCycle,
    *,
    program: bool = True,
    options: RapidOptions | None = None,
    simulation_only: Sequence[str] = (),
) -> dict[str, str]:
    """Write a cycle's plan files, its summary and (with ``program``) its RAPID module
    into the folder ``out`` (see the module). The module is rendered and checked before
    any file is written. Returns what was written: description -> file (relative to
    ``out``).

    The caller decides ``program``: a cycle that is not feasible, or was interrupted,
    gets no program from the command line (the refusal rule of every command that writes
    one), and ``simulation_only`` the lines of a program written anyway (its procedures
    end the program before it moves, see :func:`process_rapid`)."""
    from cloudtraj.report.export import to_csv

    folder = Path(out)
    module = None
    if program:
        module = process_rapid(
            folder / "x.mod", cell, cyc, options, write=False, simulation_only=simulation_only
        )
    folder.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    (folder / "lines").mkdir(exist_ok=True)
    for st in cyc.steps:
        for ln in (st.approach, st.retract):
            rel = f"lines/{_file_part(st.station)}_{ln.kind}.csv"
            to_csv(folder / rel, ln.t, ln.q, ln.qd, ln.qdd, ln.qddd)
            files[f"{st.station} {ln.kind}: t, q, q', q'', q''' (s, rad)"] = rel
    for i, p in enumerate(cyc.transfers):
        a, b = cyc.route[i], cyc.route[i + 1]
        rel = f"transfers/{i + 1}_{_file_part(a)}_{_file_part(b)}"
        p.save(folder / rel)
        files[f"{a} -> {b}: the transfer's plan"] = f"{rel}/plan.json"
    if module is not None:
        name = f"{options.module if options else 'PickAndPlace'}.mod"
        atomic_write_text(folder / name, module.text)
        files["the RAPID module"] = name
    rows = leg_rows(cell, cyc)
    record = {
        "format": PROCESS_CYCLE_FORMAT,
        "cell": cell.name,
        "route": list(cyc.route),
        "status": cyc.status.value,
        "motion_s": cyc.motion_s,
        "problems": cyc.problems(),
        "program": module is not None,
        "simulation_only": bool(module is not None and simulation_only),
        "legs": [r.to_dict() for r in rows],
        "files": files,
    }
    atomic_write_text(folder / "process_cycle.json", json.dumps(record, indent=2) + "\n")
    files["the route, its status and its legs"] = "process_cycle.json"
    return files


def _file_part(name: str) -> str:
    """A station's name as part of a file name (characters other than letters, digits,
    '_', '-' and '.' as '_')."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)[:64] or "_"


def program_refused(cyc: ProcessCycle) -> str | None:
    """Why a cycle gets no program (not feasible, interrupted), or None."""
    if cyc.status is Status.FEASIBLE:
        return None
    first = cyc.problems()[:1]
    return f"status {cyc.status.value}" + (f"; {first[0]}" if first else "")
