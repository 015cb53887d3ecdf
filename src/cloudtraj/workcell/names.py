"""The names a cell file declares (stations, robots), read from its YAML alone.

A command checks the names it was given against these before the robot is loaded and the
collision model is loaded or built (seconds to minutes), so that a typo is answered at
once, with a close match when there is one (``m1``: did you mean 'M1'?). Reading is
tolerant: an entry that is not a mapping with a string ``name`` makes the list
incomplete, and then nothing is refused here (the full load names that entry's field).
The full load checks the same names again; this is only the early, cheap answer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cloudtraj._names import did_you_mean
from cloudtraj.errors import InputError, printable

#: the built-in cells and their packaged files
BUILT_IN = {"demo": "demo_cell.yaml", "twin": "twin_cell.yaml"}


def _names(entries: Any) -> tuple[tuple[str, ...], tuple[Any, ...], bool]:
    """(names, the entries, complete) of a list of mappings with a ``name``."""
    if entries is None:
        return (), (), True
    if not isinstance(entries, list):
        return (), (), False
    ok = [e for e in entries if isinstance(e, dict) and isinstance(e.get("name"), str)]
    return tuple(e["name"] for e in ok), tuple(ok), len(ok) == len(entries)


@dataclass(frozen=True)
class CellNames:
    """The names of a cell file, for early checks of a command's arguments.

    Attributes
    ----------
    file : str
        The file as the user named it (``"demo (the built-in cell)"`` for a built-in one).
    multi : bool
        The file has ``robots`` (a cell of several robots).
    robots : tuple of str
        The robots' names (``robots[i].name``); empty in a cell of one robot.
    stations : tuple of str
        The stations' names (``stations[i].name``), in the file's order.
    station_robots : tuple of (str or None)
        The robot each station names (``stations[i].robot``), beside ``stations``.
    complete : bool
        Every entry was a mapping with a string ``name`` (and in a cell of several robots,
        every station names a robot): only then does a check refuse an unknown name.
    """

    file: str
    multi: bool
    robots: tuple[str, ...]
    stations: tuple[str, ...]
    station_robots: tuple[str | None, ...]
    complete: bool

    @classmethod
    def read(cls, cell: str) -> CellNames:
        """The names of the cell file ``cell``, or of the built-in ``"demo"`` / ``"twin"``.

        Raises
        ------
        InputError
            The file is missing, unreadable or not YAML (as its full load would say).
        """
        from cloudtraj._io import packaged_file, read_yaml

        if cell in BUILT_IN:
            with packaged_file("workcell", BUILT_IN[cell]) as path:
                data = read_yaml(path)
            file = f"{cell} (the built-in cell)"
        else:
            data = read_yaml(cell)
            file = cell
        if not isinstance(data, dict):
            return cls(file, False, (), (), (), False)
        multi = "robots" in data
        robots, _, ok_r = _names(data.get("robots")) if multi else ((), (), True)
        stations, entries, ok_s = _names(data.get("stations"))
        owners = tuple(e.get("robot") if isinstance(e.get("robot"), str) else None for e in entries)
        complete = ok_r and ok_s and (not multi or None not in owners)
        return cls(file, multi, robots, stations, owners, complete)

    def robot_stations(self, robot: str) -> tuple[str, ...]:
        """The stations of ``robot`` (``stations[i].robot``), in the file's order."""
        pairs = zip(self.stations, self.station_robots, strict=True)
        return tuple(s for s, r in pairs if r == robot)

    def check_station(self, name: str, field: str, robot: str | None = None) -> None:
        """Refuse a ``name`` that is no station of the cell (of ``robot``, when given).

        Parameters
        ----------
        name : str
            The station given.
        field : str
            Where it was given (``"--to"``, ``"--route"``), named by the error.
        robot : str, optional
            In a cell of several robots: the station must be this robot's.

        Raises
        ------
        InputError
            Naming the cell file, ``field``, the name, a close match and the stations.
        """
        if not self.complete:
            return
        known = self.stations if robot is None else self.robot_stations(robot)
        if name in known:
            return
        if robot is None:
            what = f"no station named '{printable(name)}' under 'stations'"
            have = "the cell has " + (", ".join(known) or "no stations yet")
        else:
            what = f"robot {robot} has no station '{printable(name)}' under 'stations'"
            have = "its stations are " + (", ".join(known) or "none")
        if robot is not None and name in self.stations:
            what += f" (it is robot {self.station_robots[self.stations.index(name)]}'s station)"
        else:
            what += did_you_mean(name, known)
        raise InputError(f"{what}; {have}", file=self.file, field=field, value=name)

    def check_robot(self, name: str, field: str) -> None:
        """Refuse a ``name`` that is no robot of a cell of several robots (``robots``)."""
        if not self.complete or not self.multi or name in self.robots:
            return
        raise InputError(
            f"no robot named '{printable(name)}' under 'robots'{did_you_mean(name, self.robots)}"
            f"; the cell has {', '.join(self.robots)}",
            file=self.file,
            field=field,
            value=name,
        )
