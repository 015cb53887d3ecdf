"""A small RAPID program checker for the tests, written apart from the writer.

Three levels, each usable alone:

* :func:`parse`: the syntax of one module, as a tokenizer and a recursive-descent parser:
  ``MODULE``/``ENDMODULE``, the data declarations (all before the procedures: declared
  before use), ``PROC``/``ENDPROC``, every statement ended by ``;``, brackets balanced
  (:func:`balanced`). Instructions are read by the readers of :data:`INSTRUCTIONS`
  (name -> function of the parser); a bare identifier is a procedure call; anything else
  fails.
* :func:`check_module`: the module as the controller links it: every value of its type's
  structure (:data:`SHAPES`, quaternions unit), every name a statement uses declared with
  its type or predefined (:data:`PREDEFINED`: targets, tooldata, wobjdata, loaddata,
  speeds, zones, syncidents, tasks), every call a ``PROC`` of the module.
* :class:`Program`: what the robot does with it. A robtarget reads back to joints as the
  controller finds them: the TCP in world = user frame · object frame · robtarget, the
  flange = that · inverse(tool frame), in the base frame = inverse(base) · flange, then an
  IK independent of cloudtraj's (py-opw-kinematics with ABB's IRB 6640 data sheet
  dimensions, every 2 pi turn within the limits) and the solution of the robtarget's
  confdata (cf1, cf4, cf6 the quadrants of axes 1, 4, 6, either side of an edge within
  0.01 deg; cfx the branch). :meth:`Program.check_leg` compares every target of a leg
  procedure, at its planned time (the cumulated ``\\T``), with the planned joints.
  Each move kind is checked by the method ``check_<kind>`` (``check_MoveAbsJ``,
  ``check_MoveJ``): a new kind (a ``MoveL`` leg's line) is one method more.

Pick and place (issue 33): the readers of ``SetDO``, ``WaitDI``, ``GripLoad``,
``TPWrite``, ``Stop``, ``RETRY``, ``RAISE``, ``IF ... THEN ... ENDIF`` and a procedure's
``ERROR`` section (:attr:`Module.errors`). :func:`check_module` also checks the signals
(each used as an output or as an input, never both, never the name of the module's data
or procedures, and the module's own list of the signals it needs is the ones it uses)
and that no confirmation can be skipped: a ``WaitDI`` with ``\\MaxTime`` stands in a
procedure whose ERROR handler, on ``ERR_WAIT_MAXTIME``, stops and retries (no move, no
``TRYNEXT``/``RETURN``) and raises any other error. :meth:`Program.check_line` checks a
``MoveL`` against a planned TCP line (wobj · robtarget at its ends, every planned sample
within 0.1 mm of the segment, its ``\\T`` the line's duration);
:meth:`Program.payload` reads a ``GripLoad``'s loaddata back to the flange frame through
the tool's frame.

Units: the module's (mm, deg, s); the plan's joints in rad.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

#: The tolerance of a target's joints against the plan, deg.
JOINT_TOL_DEG = 0.01

_TOKEN = re.compile(
    r"""(?P<ws>[ \t\r\n]+)|(?P<comment>![^\n]*)|(?P<num>[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)
    |(?P<ident>[A-Za-z][A-Za-z0-9_]*)|(?P<str>"[^"\n]*")|(?P<op>:=|[\[\](){},;\\=])""",
    re.X,
)

Token = tuple[str, str, int]


def tokenize(text: str) -> list[Token]:
    """(kind, text, line) of every token; comments and blanks dropped. Fails on junk."""
    out, pos, line = [], 0, 1
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        assert m, f"line {line}: cannot read {text[pos : pos + 20]!r}"
        kind = m.lastgroup or ""
        if kind not in ("ws", "comment"):
            out.append((kind, m.group(), line))
        line += m.group().count("\n")
        pos = m.end()
    return out


def balanced(toks: list[Token]) -> None:
    """Every ``[``, ``(`` and ``{`` closed by its own kind, and none open across a ``;``."""
    pairs = {"]": "[", ")": "(", "}": "{"}
    stack: list[tuple[str, int]] = []
    for _, s, line in toks:
        if s in "[({":
            stack.append((s, line))
        elif s in pairs:
            assert stack and stack[-1][0] == pairs[s], f"line {line}: unbalanced {s!r}"
            stack.pop()
        elif s == ";":
            assert not stack, f"line {line}: {stack[-1][0]!r} of line {stack[-1][1]} not closed"
    assert not stack, f"{stack[-1][0]!r} of line {stack[-1][1]} never closed"


@dataclass
class Move:
    target: str
    switches: list[str]
    speed: str
    time: float | None
    zone: str
    tool: str
    tload: str | None
    kind: str = "MoveAbsJ"
    wobj: str | None = None
    line: int = 0


@dataclass
class Module:
    name: str
    #: name -> (storage, type, value)
    decls: dict[str, tuple[str, str, Any]]
    #: name -> statements (Move, or tuples ("call", name), ("WaitTime", s), ...)
    procs: dict[str, list[Any]]
    text: str = field(repr=False, default="")
    #: name -> the statements of the procedure's ERROR handler (procedures that have one)
    errors: dict[str, list[Any]] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:  # mod["decls"], as the older tests read it
        return getattr(self, key)


#: RAPID's predefined data of each type that the modules may use without declaring
#: (from ABB's RAPID reference: speeddata v5..v7000 and vmax, zonedata fine and z0..z200,
#: tool0, wobj0, load0), written out here independently of the writer.
PREDEFINED = {
    "speeddata": {f"v{v}" for v in (5, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400,
                                    500, 600, 800, 1000, 1500, 2000, 2500, 3000, 4000, 5000,
                                    6000, 7000)} | {"vmax"},
    "zonedata": {"fine"} | {f"z{v}" for v in (0, 1, 5, 10, 15, 20, 30, 40, 50, 60, 80, 100,
                                              150, 200)},
    "tooldata": {"tool0"},
    "wobjdata": {"wobj0"},
    "loaddata": {"load0"},
}  # fmt: skip


def _read_move(p: Parser, kind: str) -> Move:
    line = p.peek()[2]
    target = p.take(kind="ident")
    switches = []
    while p.peek()[1] == "\\":
        p.take("\\")
        switches.append(p.take(kind="ident"))
    p.take(",")
    speed = p.take(kind="ident")
    time = None
    if p.peek()[1] == "\\":
        p.take("\\")
        p.take("T")
        p.take(":=")
        time = float(p.take(kind="num"))
    p.take(",")
    zone = p.take(kind="ident")
    p.take(",")
    tool = p.take(kind="ident")
    tload = wobj = None
    while p.peek()[1] == "\\":
        p.take("\\")
        opt = p.take(kind="ident")
        p.take(":=")
        if opt == "TLoad":
            tload = p.take(kind="ident")
        elif opt == "WObj" and kind != "MoveAbsJ":
            wobj = p.take(kind="ident")
        else:
            raise AssertionError(f"line {line}: {kind}: unknown optional argument \\{opt}")
    return Move(target, switches, speed, time, zone, tool, tload, kind, wobj, line)


def _read_wait_sync(p: Parser, _: str) -> tuple[str, str, str, bool]:
    inpos = False
    if p.peek()[1] == "\\":
        p.take("\\")
        p.take("InPos")
        inpos = True
        p.take(",")
    sync = p.take(kind="ident")
    p.take(",")
    return ("WaitSyncTask", sync, p.take(kind="ident"), inpos)


def _read_wait_time(p: Parser, _: str) -> tuple[str, float]:
    p.take("\\")
    p.take("InPos")
    p.take(",")
    return ("WaitTime", float(p.take(kind="num")))


def _read_digital(p: Parser, instr: str) -> tuple[str, int]:
    """``signal, value`` of SetDO / WaitDI: the value a digital one, 0 or 1."""
    sig = p.take(kind="ident")
    p.take(",")
    value = float(p.take(kind="num"))
    assert value in (0, 1), f"{instr} {sig}: a digital value is 0 or 1, not {value}"
    return sig, int(value)


def _read_set_do(p: Parser, _: str) -> tuple[str, str, int]:
    return ("SetDO", *_read_digital(p, "SetDO"))


def _read_wait_di(p: Parser, _: str) -> tuple[str, str, int, float | None, str | None]:
    sig, value = _read_digital(p, "WaitDI")
    maxtime = flag = None
    while p.peek()[1] == "\\":
        p.take("\\")
        opt = p.take(kind="ident")
        p.take(":=")
        if opt == "MaxTime":
            maxtime = float(p.take(kind="num"))
            assert maxtime > 0, f"WaitDI {sig}: \\MaxTime must be > 0"
        elif opt == "TimeFlag":
            flag = p.take(kind="ident")
        else:
            raise AssertionError(f"WaitDI: unknown optional argument \\{opt}")
    return ("WaitDI", sig, value, maxtime, flag)


def _read_grip_load(p: Parser, _: str) -> tuple[str, str]:
    return ("GripLoad", p.take(kind="ident"))


def _read_tp_write(p: Parser, _: str) -> tuple[str, str]:
    k, s, line = p.peek()
    assert k == "str", f"line {line}: TPWrite takes a string, got {s!r}"
    text = p.take()[1:-1]
    assert len(text) <= 80, f"line {line}: TPWrite shows at most 80 characters ({len(text)})"
    assert "\\" not in text, f"line {line}: a backslash in a RAPID string"
    return ("TPWrite", text)


def _read_bare(p: Parser, word: str) -> tuple[str]:
    return (word,)


#: instruction -> its reader (the parser, the instruction's name) -> statement. A new
#: instruction (SetDO, WaitDI, ...) is one entry more.
INSTRUCTIONS: dict[str, Callable[[Parser, str], Any]] = {
    "MoveAbsJ": _read_move,
    "MoveJ": _read_move,
    "MoveL": _read_move,
    "WaitSyncTask": _read_wait_sync,
    "WaitTime": _read_wait_time,
    "SetDO": _read_set_do,
    "WaitDI": _read_wait_di,
    "GripLoad": _read_grip_load,
    "TPWrite": _read_tp_write,
    "Stop": _read_bare,
    "RETRY": _read_bare,
    "RAISE": _read_bare,
    "TRYNEXT": _read_bare,
    "RETURN": _read_bare,
    "EXIT": _read_bare,
}


class Parser:
    """Recursive descent over the tokens of one module (RAPID keywords ignore case)."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.toks = tokenize(text)
        balanced(self.toks)
        self.i = 0

    def peek(self) -> Token:
        return self.toks[self.i] if self.i < len(self.toks) else ("eof", "", -1)

    def take(self, want: str | None = None, kind: str | None = None) -> str:
        k, s, line = self.peek()
        if want is not None and s.lower() != want.lower():
            raise AssertionError(f"line {line}: expected {want!r}, got {s!r}")
        if kind is not None and k != kind:
            raise AssertionError(f"line {line}: expected a {kind}, got {s!r}")
        self.i += 1
        return s

    def value(self) -> Any:
        k, s, _ = self.peek()
        if s == "[":
            self.take("[")
            items = [self.value()]
            while self.peek()[1] == ",":
                self.take(",")
                items.append(self.value())
            self.take("]")
            return items
        if k == "num":
            return float(self.take())
        if k == "str":
            return self.take()
        if s.upper() in ("TRUE", "FALSE"):
            return self.take().upper() == "TRUE"
        return self.take(kind="ident")

    def module(self) -> Module:
        self.take("MODULE")
        name = self.take(kind="ident")
        decls: dict[str, tuple[str, str, Any]] = {}
        procs: dict[str, list[Any]] = {}
        errors: dict[str, list[Any]] = {}
        while self.peek()[1].upper() in ("CONST", "PERS", "TASK", "VAR"):
            storage = self.take().upper()
            if storage == "TASK":
                storage += " " + self.take("PERS").upper()
            typ = self.take(kind="ident")
            dname = self.take(kind="ident")
            assert dname.lower() not in {d.lower() for d in decls}, f"{dname} declared twice"
            if self.peek()[1] == "{":  # an array: name{n}
                self.take("{")
                self.take(kind="num")
                self.take("}")
            if self.peek()[1] == ";":  # VAR syncident s;
                assert storage == "VAR", f"{dname}: only a VAR may be left without a value"
                decls[dname] = (storage, typ, None)
                self.take(";")
                continue
            self.take(":=")
            decls[dname] = (storage, typ, self.value())
            self.take(";")
        while self.peek()[1].upper() == "PROC":
            self.take("PROC")
            pname = self.take(kind="ident")
            assert pname.lower() not in {p.lower() for p in procs}, f"PROC {pname} twice"
            self.take("(")
            self.take(")")
            procs[pname] = self.statements(("ENDPROC", "ERROR"))
            if self.peek()[1].upper() == "ERROR":
                self.take("ERROR")
                errors[pname] = self.statements(("ENDPROC",))
            self.take("ENDPROC")
        k, s, line = self.peek()
        assert s.upper() not in ("CONST", "PERS", "TASK", "VAR"), (
            f"line {line}: a declaration after the procedures"
        )
        self.take("ENDMODULE")
        assert self.peek()[0] == "eof", f"text after ENDMODULE: {self.peek()}"
        return Module(name, decls, procs, self.text, errors)

    def statements(self, until: tuple[str, ...] = ("ENDPROC",)) -> list[Any]:
        """Statements up to (not including) one of the words ``until``; an ``IF c THEN
        ... ENDIF`` is ``("IF", condition tokens, body)``."""
        out: list[Any] = []
        while self.peek()[1].upper() not in (*until, ""):
            word = self.take(kind="ident")
            if word.upper() == "IF":
                cond = []
                while self.peek()[1].upper() != "THEN":
                    assert self.peek()[0] != "eof", "IF without THEN"
                    cond.append(self.take())
                self.take("THEN")
                body = self.statements(("ENDIF",))
                self.take("ENDIF")
                out.append(("IF", cond, body))
                continue
            if word in INSTRUCTIONS:
                out.append(INSTRUCTIONS[word](self, word))
            else:
                assert word.upper() not in ("ERROR", "ENDIF", "THEN", "ELSE"), (
                    f"line {self.toks[self.i - 1][2]}: {word} out of place"
                )
                out.append(("call", word))
            self.take(";")
        return out


def parse(text: str) -> Module:
    return Parser(text).module()


def _shape(v: Any) -> Any:
    return [_shape(x) for x in v] if isinstance(v, list) else type(v).__name__


#: The structure of each data type's value (nested lists of float/bool/str leaves).
SHAPES = {
    "jointtarget": [["float"] * 6, ["float"] * 6],
    "robtarget": [["float"] * 3, ["float"] * 4, ["float"] * 4, ["float"] * 6],
    "wobjdata": ["bool", "bool", "str", [["float"] * 3, ["float"] * 4],
                 [["float"] * 3, ["float"] * 4]],
    "tooldata": ["bool", [["float"] * 3, ["float"] * 4],
                 ["float", ["float"] * 3, ["float"] * 4, "float", "float", "float"]],
    "loaddata": ["float", ["float"] * 3, ["float"] * 4, "float", "float", "float"],
    "zonedata": ["bool"] + ["float"] * 6,
}  # fmt: skip


def check_module(text: str) -> Module:
    """Parse a module and check it as the controller would link it: every data value of
    its type's structure (quaternions unit), every name a move or statement uses declared
    in the module (of the right type) or predefined, every call a PROC of the module."""
    mod = parse(text)
    decls = mod.decls
    for name, (_, typ, value) in decls.items():
        if typ in SHAPES:
            assert _shape(value) == SHAPES[typ], f"{name}: not a {typ}: {value}"
        if typ == "robtarget":
            assert abs(np.linalg.norm(value[1]) - 1) < 1e-6, name
            assert all(float(c).is_integer() for c in value[2]), name
        if typ in ("tooldata", "wobjdata"):
            quat = value[1][1] if typ == "tooldata" else value[3][1]
            assert abs(np.linalg.norm(quat) - 1) < 1e-6, name

    def declared(name: str, typ: str) -> None:
        if name in PREDEFINED.get(typ, set()):
            return
        assert name in decls, f"{name} ({typ}) is neither declared nor predefined"
        assert decls[name][1] == typ, f"{name} is a {decls[name][1]}, used as {typ}"

    for body in [*mod.procs.values(), *mod.errors.values()]:
        for st in _flat(body):
            if isinstance(st, Move):
                declared(st.target, "jointtarget" if st.kind == "MoveAbsJ" else "robtarget")
                declared(st.speed, "speeddata")
                declared(st.zone, "zonedata")
                declared(st.tool, "tooldata")
                if st.tload is not None:
                    declared(st.tload, "loaddata")
                if st.wobj is not None:
                    declared(st.wobj, "wobjdata")
            elif st[0] == "call":
                assert st[1] in mod.procs, f"calls {st[1]}, which is not a PROC here"
            elif st[0] == "WaitSyncTask":
                declared(st[1], "syncident")
                declared(st[2], "tasks")
            elif st[0] == "GripLoad":
                declared(st[1], "loaddata")
    _check_signals(mod)
    for proc in mod.procs:
        _check_confirmations(mod, proc)
    return mod


def _flat(body: list[Any]) -> list[Any]:
    """The statements of a body, those inside IF ... ENDIF included."""
    out: list[Any] = []
    for st in body:
        if isinstance(st, tuple) and st[0] == "IF":
            out += _flat(st[2])
        else:
            out.append(st)
    return out


_SIGNALS = re.compile(r"! I/O signals [^:]*: (.*)\.$", re.M)
_SIGNAL = re.compile(r"([A-Za-z][A-Za-z0-9_]*) \(digital (output|input)")


def _check_signals(mod: Module) -> None:
    """Each signal used as one kind (SetDO: an output, WaitDI: an input), never both;
    none named as the module's data or procedures (it would shadow the I/O signal); the
    module's list of the signals it needs is exactly those it uses, each of its kind."""
    used: dict[str, str] = {}
    for body in [*mod.procs.values(), *mod.errors.values()]:
        for st in _flat(body):
            if isinstance(st, tuple) and st[0] in ("SetDO", "WaitDI"):
                kind = "output" if st[0] == "SetDO" else "input"
                seen = used.setdefault(st[1].lower(), kind)
                assert seen == kind, f"signal {st[1]} used as an {seen} and an {kind}"
    names = {n.lower() for n in (*mod.decls, *mod.procs)}
    clash = sorted(set(used) & names)
    assert not clash, f"signal {clash[0]} is also the name of the module's data or procedure"
    stated = _SIGNALS.findall(mod.text)
    assert len(stated) <= 1, "the signals are listed twice"
    listed = {n.lower(): k for n, k in _SIGNAL.findall(stated[0])} if stated else {}
    assert listed == used, f"the module lists the signals {listed}, uses {used}"


def _check_confirmations(mod: Module, proc: str) -> None:
    """A WaitDI with \\MaxTime and no \\TimeFlag raises ERR_WAIT_MAXTIME when the time
    runs out. Its procedure must handle that by stopping and retrying (the robot never
    moves on without the input): an ERROR handler whose ERR_WAIT_MAXTIME branch has Stop
    then RETRY and no move, TRYNEXT or RETURN, and that raises every other error."""
    waits = [s for s in mod.procs[proc] if isinstance(s, tuple) and s[0] == "WaitDI"]
    timed = [w for w in waits if w[3] is not None and w[4] is None]
    assert not [w for w in waits if w[4] is not None], (
        f"{proc}: WaitDI \\TimeFlag lets the program move on without the input"
    )
    if not timed:
        return
    handler = mod.errors.get(proc)
    assert handler is not None, f"{proc}: WaitDI \\MaxTime without an ERROR handler"
    branches = [s for s in handler if isinstance(s, tuple) and s[0] == "IF"]
    mine = [b for b in branches if [c.upper() for c in b[1]] == ["ERRNO", "=", "ERR_WAIT_MAXTIME"]]
    assert len(mine) == 1, f"{proc}: no ERR_WAIT_MAXTIME branch in the ERROR handler"
    body = [s[0] if isinstance(s, tuple) else s.kind for s in mine[0][2]]
    assert not {"MoveL", "MoveJ", "MoveAbsJ", "TRYNEXT", "RETURN"} & set(body), (
        f"{proc}: the ERR_WAIT_MAXTIME branch moves on ({body})"
    )
    assert "Stop" in body and body[-1] == "RETRY" and body.index("Stop") < len(body) - 1, (
        f"{proc}: the ERR_WAIT_MAXTIME branch must Stop, then RETRY ({body})"
    )
    last = handler[-1]
    assert isinstance(last, tuple) and last[0] == "RAISE", f"{proc}: other errors not raised"


# --------------------------------------------------------------------------- poses


def pose(v: Any) -> np.ndarray:
    """(4, 4) m of a RAPID pose ``[[x, y, z] mm, [q1..q4]]`` (q1 the scalar part)."""
    T = np.eye(4)
    q1, q2, q3, q4 = v[1]
    T[:3, :3] = Rotation.from_quat([q2, q3, q4, q1]).as_matrix()
    T[:3, 3] = np.asarray(v[0]) / 1000.0
    return T


_BASE = re.compile(
    r"Calibrate this task's robot base frame in the world to\s*!\s*"
    r"\[([-\d.e,]+)\],\[([-\d.e,]+)\]"
)


def stated_base(text: str) -> np.ndarray | None:
    """The base frame (4, 4) m a module's comments tell the technician to calibrate, or
    None when it states none (its world is the robot's base frame)."""
    m = _BASE.search(text)
    if m is None:
        return None
    xyz, quat = ([float(x) for x in m.group(k).split(",")] for k in (1, 2))
    return pose([xyz, quat])


# --------------------------------------------------------------------------- IK


def _irb6640() -> Any:
    """py-opw-kinematics' IRB 6640 (ABB's data sheet dimensions, m)."""
    import py_opw_kinematics as opw

    km = opw.KinematicModel(
        a1=0.32, a2=-0.2, b=0.0, c1=0.78, c2=1.075, c3=1.142, c4=0.2,
        offsets=(0, 0, -np.pi / 2, 0, 0, 0), flip_axes=(False,) * 6,
    )  # fmt: skip
    return opw.Robot(km, degrees=False)


def _quadrants(a_deg: float, tol: float = JOINT_TOL_DEG) -> set[int]:
    """The quadrants ``floor(a / 90)`` that name an angle, both sides within tol of an edge."""
    return {math.floor((a_deg - tol) / 90.0), math.floor((a_deg + tol) / 90.0)}


def ik_in_conf(robot: Any, flange: np.ndarray, conf: Any) -> np.ndarray:
    """Joints (6,) deg of the one IK solution of a flange pose (4, 4) m in the base frame
    in the configuration ``conf`` [cf1, cf4, cf6, cfx] (the controller's choice)."""
    from scipy.spatial.transform import RigidTransform

    from cloudtraj.robot.confdata import confdata

    assert "6640" in robot.name, f"the checker knows the IRB 6640's dimensions, not {robot.name}"
    sols = np.array(_irb6640().inverse(RigidTransform.from_matrix(flange)), dtype=float)
    lo, hi = robot.limits.lower, robot.limits.upper
    cands = []
    for s in sols:
        if not np.all(np.isfinite(s)):
            continue
        turns = [[0.0]] * 6
        for j in (0, 3, 5):  # the axes whose 2 pi copies are other solutions
            turns[j] = [k * 2 * np.pi for k in (-2, -1, 0, 1, 2)]
        for d in np.array(np.meshgrid(*turns, indexing="ij")).reshape(6, -1).T:
            q = s + d
            if np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9):
                cands.append(q)
    assert cands, "the robtarget is out of reach"
    cq = np.array(cands)
    cfx = confdata(robot, cq)[:, 3]
    deg = np.degrees(cq)
    ok = [
        int(conf[0]) in _quadrants(q[0])
        and int(conf[1]) in _quadrants(q[3])
        and int(conf[2]) in _quadrants(q[5])
        and int(conf[3]) == int(x)
        for q, x in zip(deg, cfx, strict=True)
    ]
    match = deg[np.array(ok)]
    assert len(match) >= 1, f"no IK solution in the configuration {list(conf)}"
    assert np.ptp(match, axis=0).max() < JOINT_TOL_DEG, f"the confdata {list(conf)} is ambiguous"
    return np.asarray(match[0])


# --------------------------------------------------------------------------- programs


class Program:
    """A checked module and what its moves do on a robot whose base frame is ``base``
    (4, 4) m in the module's world (identity: a single robot's world is its base frame).
    With a ``base``, the module must state that base frame for calibration."""

    def __init__(self, text: str, robot: Any = None, base: Any = None) -> None:
        self.mod = check_module(text)
        self.robot = robot
        self.base = np.eye(4) if base is None else np.asarray(base, dtype=float)
        said = stated_base(text)
        if base is not None:
            assert said is not None, "the module states no base frame to calibrate"
            np.testing.assert_allclose(said, self.base, atol=1e-6)

    def decl(self, name: str, typ: str) -> Any:
        storage, t, value = self.mod.decls[name]
        assert t == typ, f"{name} is a {t}, not a {typ}"
        return value

    def frame(self, wobj: str | None) -> np.ndarray:
        """The object frame (4, 4) m in the world of a work object: uframe · oframe."""
        if wobj in (None, "wobj0"):
            return np.eye(4)
        v = self.decl(wobj, "wobjdata")
        return pose(v[3]) @ pose(v[4])

    def tool(self, name: str) -> np.ndarray:
        return np.eye(4) if name == "tool0" else pose(self.decl(name, "tooldata")[1])

    def world_tcp(self, mv: Move) -> np.ndarray:
        """The TCP pose (4, 4) m in the world of a move to a robtarget."""
        rt = self.decl(mv.target, "robtarget")
        return self.frame(mv.wobj) @ pose(rt[:2])

    def joints(self, mv: Move) -> np.ndarray:
        """Joints (6,) deg the robot moves to: a jointtarget's, or a robtarget's read back
        through the IK in its confdata."""
        if mv.kind == "MoveAbsJ":
            robax, extax = self.decl(mv.target, "jointtarget")
            assert len(robax) == 6 and extax == [9e9] * 6
            return np.asarray(robax, dtype=float)
        rt = self.decl(mv.target, "robtarget")
        flange = np.linalg.inv(self.base) @ self.world_tcp(mv) @ np.linalg.inv(self.tool(mv.tool))
        return ik_in_conf(self.robot, flange, rt[2])

    def moves(self, proc: str) -> list[Move]:
        return [s for s in self.mod.procs[proc] if isinstance(s, Move)]

    def check_leg(
        self,
        proc: str,
        planned: Callable[[np.ndarray], np.ndarray],
        *,
        untimed_start: bool,
        tol_deg: float = JOINT_TOL_DEG,
    ) -> np.ndarray:
        """Every target of a leg procedure against the plan: ``planned`` maps times (N,) s
        from the leg's start to joints (N, 6) rad. With ``untimed_start`` the first move is
        the untimed move to the start (t = 0); the timed moves' targets are at the
        cumulated ``\\T``. Each move is checked by ``check_<kind>``. Returns the targets'
        times (M,) s."""
        moves = self.moves(proc)
        if untimed_start:
            assert moves[0].time is None, f"{proc}: the first move is not untimed"
            timed = moves[1:]
            self.check_move(moves[0], 0.0, 0.0, planned, tol_deg)
        else:
            timed = moves
        assert all(mv.time is not None for mv in timed), f"{proc}: an untimed move"
        t = 0.0
        times = [0.0]
        for mv in timed:
            t0, t = t, t + float(mv.time or 0.0)
            self.check_move(mv, t0, t, planned, tol_deg)
            times.append(t)
        return np.array(times)

    def check_move(
        self, mv: Move, t0: float, t1: float, planned: Callable[[np.ndarray], np.ndarray],
        tol_deg: float,
    ) -> None:  # fmt: skip
        """The move from planned time t0 to t1 s: by its kind's ``check_<kind>``."""
        getattr(self, f"check_{mv.kind}")(mv, t0, t1, planned, tol_deg)

    def _at(self, mv: Move, t1: float, planned: Callable[[np.ndarray], np.ndarray],
            tol_deg: float) -> None:  # fmt: skip
        want = np.degrees(planned(np.array([t1]))[0])
        got = self.joints(mv)
        err = float(np.abs(got - want).max())
        assert err <= tol_deg, (
            f"{mv.kind} {mv.target} (line {mv.line}) at t = {t1:.4f} s: joints {got.round(4)} "
            f"deg, planned {want.round(4)}: {err:.4f} deg apart"
        )

    def check_MoveAbsJ(self, mv: Move, t0: float, t1: float, planned: Any, tol: float) -> None:
        self._at(mv, t1, planned, tol)

    def check_MoveJ(self, mv: Move, t0: float, t1: float, planned: Any, tol: float) -> None:
        self._at(mv, t1, planned, tol)

    # ------------------------------------------------------------------ pick and place

    def target_pose(self, name: str, wobj: str | None) -> np.ndarray:
        """The TCP pose (4, 4) m in the world of robtarget ``name`` in work object ``wobj``."""
        return self.frame(wobj) @ pose(self.decl(name, "robtarget")[:2])

    def flange_tcp(self, q: np.ndarray, tool: str) -> np.ndarray:
        """TCP positions (N, 3) m in the world of joints q (N, 6) rad, by the checker's own
        kinematics (py-opw-kinematics' IRB 6640) and the module's tool frame."""
        robot = _irb6640()
        tf = self.tool(tool)
        return np.array([(self.base @ robot.forward(qk).as_matrix() @ tf)[:3, 3] for qk in q])

    def check_line(
        self, mv: Move, start: tuple[str, str | None], q: np.ndarray, duration_s: float,
        tol_m: float = 1e-4,
    ) -> float:  # fmt: skip
        """A ``MoveL`` from robtarget ``start`` (name, wobj) against a planned line whose
        joints are q (K, 6) rad: the two robtargets are the planned TCP at the line's
        ends and every planned sample's TCP lies within ``tol_m`` of the straight segment
        between them (the path the controller's MoveL follows); the orientation is the
        same at both ends; the move's \\T is the line's duration; the robtarget reads back
        through the independent IK to the planned end joints. Returns the largest
        distance of a sample from the segment, m."""
        assert mv.kind == "MoveL", f"line {mv.line}: a {mv.kind}, not a MoveL"
        assert mv.time is not None and abs(mv.time - duration_s) < 1e-4, (mv.time, duration_s)
        a, b = self.target_pose(*start), self.target_pose(mv.target, mv.wobj)
        tcp = self.flange_tcp(q, mv.tool)
        assert np.linalg.norm(tcp[0] - a[:3, 3]) <= tol_m, "the line starts elsewhere"
        assert np.linalg.norm(tcp[-1] - b[:3, 3]) <= tol_m, "the line ends elsewhere"
        ang = Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude()
        # the robtargets: the TCP of joints written to 1e-4 deg (1.7e-6 rad each)
        assert ang < 2e-5, f"the tool turns by {np.degrees(ang):.4f} deg on a straight line"
        u = b[:3, 3] - a[:3, 3]
        s = np.clip((tcp - a[:3, 3]) @ u / (u @ u), 0.0, 1.0)
        off = float(np.linalg.norm(tcp - (a[:3, 3] + s[:, None] * u), axis=1).max())
        assert off <= tol_m, f"a planned sample lies {off * 1000:.3f} mm off the MoveL's line"
        np.testing.assert_allclose(self.joints(mv), np.degrees(q[-1]), atol=JOINT_TOL_DEG)
        return off

    def payload(self, load: str, tool: str) -> tuple[float, np.ndarray, np.ndarray]:
        """A GripLoad's loaddata read back to the flange frame: (mass kg, centre of mass
        (3,) m, inertia (3, 3) kg m^2 about it). ABB defines a payload's cog and axes of
        moment in the tool frame, so flange = tframe · cog, I = R A diag(ix, iy, iz) A^T
        R^T with R the tool frame's rotation and A the axes of moment."""
        mass, cog, aom, ix, iy, iz = self.decl(load, "loaddata")
        tf = self.tool(tool)
        A = pose([[0, 0, 0], aom])[:3, :3]
        com = (tf @ np.r_[np.asarray(cog) / 1000.0, 1.0])[:3]
        R = tf[:3, :3] @ A
        return float(mass), com, R @ np.diag([ix, iy, iz]) @ R.T


# --------------------------------------------------------------------------- pick and place


def check_process_program(text: str, cell: Any, cyc: Any) -> Program:
    """Check a pick-and-place module against its cycle (a ``ProcessCycle`` planned in the
    one-robot ``cell``), return the checked program: ``main`` moves untimed to the first
    stand-off and calls the stations' procedures and the transfers in turn; each station's
    procedure is MoveL to its pick point (the station's taught pose within 0.1 mm), SetDO,
    WaitDI, GripLoad, the dwell, MoveL back to its stand-off, each MoveL the planned line
    (:meth:`Program.check_line`); the GripLoad after a grip the part's mass, centre of
    mass and inertia (read back to the flange frame) and load0 after a release; every
    transfer's targets the planned joints (:meth:`Program.check_leg`), without \\TLoad."""
    prog = Program(text, cell.robot)
    main = prog.mod.procs["main"]
    calls = [s[1] for s in main if isinstance(s, tuple) and s[0] == "call"]
    steps, legs = calls[0::2], calls[1::2]
    assert len(steps) == len(cyc.steps) and len(legs) == len(cyc.transfers)
    first = prog.moves("main")[0]
    assert first.time is None and first.target == f"p{cyc.route[0]}_above"
    np.testing.assert_allclose(prog.joints(first), np.degrees(cyc.steps[0].approach.q[0]),
                               atol=0.01)  # fmt: skip
    assert ("GripLoad", "load0") in main  # the cycle starts with the gripper empty
    inv_base = np.linalg.inv(cell.base)
    for k, st in enumerate(cyc.steps):
        body = prog.mod.procs[steps[k]]
        app, ret = [m for m in prog.moves(steps[k]) if m.kind == "MoveL"]
        name = st.station
        assert (app.target, ret.target) == (f"p{name}", f"p{name}_above")
        machine = cell.station(name).machine
        assert app.wobj == ret.wobj == f"wobj{machine}"
        # the station's robtarget is the pick point: its taught pose, within 0.1 mm
        pick = inv_base @ cell.station(name).pick
        got = prog.target_pose(app.target, app.wobj)
        assert np.linalg.norm(got[:3, 3] - pick[:3, 3]) < 1e-4
        # (the robtargets are the TCP of the joints as written, to 1e-4 deg: 1.7e-6 rad)
        assert Rotation.from_matrix(got[:3, :3].T @ pick[:3, :3]).magnitude() < 2e-5
        # each MoveL is the planned line
        prog.check_line(app, (f"p{name}_above", app.wobj), st.approach.q, st.approach.duration_s)
        prog.check_line(ret, (app.target, app.wobj), st.retract.q, st.retract.duration_s)
        # the gripper's I/O, then the load it leaves, then the dwell
        kinds = [s[0] if isinstance(s, tuple) else s.kind for s in body]
        assert kinds == ["MoveL", "SetDO", "WaitDI", "GripLoad", "WaitTime", "MoveL"], kinds
        grip = st.process.action == "grip"
        pr = st.process
        assert body[1] == ("SetDO", pr.do, int(grip))
        assert body[2] == ("WaitDI", pr.di, int(grip), pr.timeout_s, None)
        assert body[4] == ("WaitTime", pr.dwell_s)
        if grip:
            mass, com, inertia = prog.payload(body[3][1], app.tool)
            assert cell.part is not None
            assert mass == cell.part.mass
            np.testing.assert_allclose(com, cell.part.com, atol=1e-5)  # cog: 0.01 mm
            np.testing.assert_allclose(inertia, cell.part.inertia, atol=1e-4)
        else:
            assert body[3] == ("GripLoad", "load0")
    for i, p in enumerate(cyc.transfers):
        assert all(m.tload is None for m in prog.moves(legs[i]))  # GripLoad's, not \TLoad's
        prog.check_leg(legs[i], lambda t, p=p: p.trajectory.sample(t).q, untimed_start=False)
        assert prog.moves(legs[i])[-1].target == f"p{cyc.route[i + 1]}_above"
    return prog
