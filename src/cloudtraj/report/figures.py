"""Static report figures as PNG files (matplotlib, Agg canvas, no global pyplot state).

Every function takes plain arrays (no planner objects) and writes one PNG atomically.
Units are SI: positions in m, times in s, joint jerks in rad/s³, jerk integrals in rad²/s⁵.
The output is deterministic for the same input: cloud subsampling is seeded and the PNG
carries no software/date metadata.

matplotlib is imported inside the functions so that ``import cloudtraj`` stays fast.
"""

from __future__ import annotations

import functools
import io
import logging
import os
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._io import atomic_write_bytes
from cloudtraj.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["jerk_profiles", "cloud_map", "pareto_front", "non_dominated"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
PathLike = str | os.PathLike[str]
Color = str | tuple[float, float, float] | tuple[float, float, float, float]

#: Seed of the deterministic cloud subsampling (figures and viewer).
SUBSAMPLE_SEED = 0
_DPI = 120


# --------------------------------------------------------------------------- validation
# (shared with cloudtraj.report.viewer)


def _array(value: Any, field: str, want: str, who: str | None = None) -> FloatArray:
    """``value`` as a finite float64 array of the shape ``want``, e.g. ``"(N, 3)"``.

    ``want`` is parsed: its number of entries is the number of dimensions, and integer
    entries are exact lengths. ``who`` (e.g. ``"cloud 'press'"``) starts the message.
    """
    dims = [d.strip() for d in want.strip("()").split(",") if d.strip()]
    pre = f"{who} " if who else ""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{pre}must be a numeric array of shape {want}", field=field) from exc
    ok = arr.ndim == len(dims) and all(
        not d.isdigit() or int(d) == n for d, n in zip(dims, arr.shape, strict=True)
    )
    if not ok:
        raise InputError(f"{pre}must have shape {want}, got {arr.shape}", field=field)
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = idx[0] if len(idx) == 1 else idx
        raise InputError(f"{pre}contains NaN or inf at index {where}", field=field)
    return arr


def _label(value: Any, field: str) -> str:
    if not isinstance(value, str):
        raise InputError("must be a str", field=field, value=value)
    return value


def _color(value: Any, field: str, who: str) -> str:
    """A matplotlib/CSS color as ``#rrggbb`` (or ``#rrggbbaa`` with alpha)."""
    from matplotlib.colors import to_hex

    try:
        return str(to_hex(value, keep_alpha=not isinstance(value, str) and len(value) == 4))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{who}: not a valid color", field=field, value=value) from exc


def _entries(value: Any, field: str, arity: int, what: str) -> list[tuple[Any, ...]]:
    """Check that ``value`` is a sequence of ``arity``-tuples."""
    if isinstance(value, (str, bytes, np.ndarray)) or not isinstance(value, Sequence):
        raise InputError(
            f"must be a list of {what} tuples", field=field, value=type(value).__name__
        )
    out = []
    for i, item in enumerate(value):
        if isinstance(item, (str, bytes)) or not isinstance(item, Sequence) or len(item) != arity:
            raise InputError(f"must be a tuple {what}", field=f"{field}[{i}]")
        out.append(tuple(item))
    return out


def _point_sets(
    value: Any, field: str, kind: str, *, with_color: bool = True, min_points: int = 0
) -> list[tuple[str, FloatArray, str | None]]:
    """Validate a list of ``(name, points (N, 3), color)`` (or ``(name, points)``)."""
    what = "(name, points (N, 3) m, color)" if with_color else "(label, points (p, 3) m)"
    shape = "(N, 3)" if min_points == 0 else ("(K, 3)" if with_color else "(p, 3)")
    out: list[tuple[str, FloatArray, str | None]] = []
    for i, item in enumerate(_entries(value, field, 3 if with_color else 2, what)):
        name = _label(item[0], f"{field}[{i}].name")
        who = f"{kind} {name!r}"
        pts = _array(item[1], f"{field}[{i}].points", shape, who)
        if pts.shape[0] < min_points:
            raise InputError(
                f"{who} needs at least {min_points} point(s), got {pts.shape[0]}",
                field=f"{field}[{i}].points",
            )
        color = _color(item[2], f"{field}[{i}].color", who) if with_color else None
        out.append((name, pts, color))
    return out


def _subsample(sizes: Sequence[int], max_points: int, seed: int = SUBSAMPLE_SEED) -> list[Any]:
    """Indices keeping at most ``max_points`` points in total, proportionally per set.

    Returns, per set, ``slice(None)`` (keep all) or a sorted index array. Seeded, so the
    selection is the same for the same sizes. Every non-empty set keeps at least 1 point.
    """
    total = int(sum(sizes))
    if total <= max_points:
        return [slice(None)] * len(sizes)
    rng = np.random.default_rng(seed)
    out: list[Any] = []
    for n in sizes:
        keep = max(1, int(n * max_points // total)) if n else 0
        if keep >= n:
            out.append(slice(None))
        else:
            out.append(np.sort(rng.choice(n, size=keep, replace=False)))
    return out


def _check_path(path: Any) -> str:
    if not isinstance(path, (str, os.PathLike)):
        raise InputError("output path must be a str or os.PathLike", value=path)
    return os.fspath(path)


def _check_title(title: Any) -> str | None:
    if title is not None and not isinstance(title, str):
        raise InputError("title must be a str or None", value=title)
    return title


def _positive_int(value: Any, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name} must be an int >= {minimum}", value=value)
    return int(value)


# --------------------------------------------------------------------------- output

_F = TypeVar("_F", bound=Callable[..., Any])


def _literal_text(func: _F) -> _F:
    """Run a figure function with mathtext off: names and titles (``$x$``) drawn literally."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        import matplotlib

        with matplotlib.rc_context({"text.parse_math": False}):
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _power_of_ten(value: float, pos: object = None) -> str:
    """A log axis' tick label as plain text, ``10²``: matplotlib's own labels are mathtext
    (``$\\mathdefault{10^{2}}$``), which the figures turn off so that user names print
    literally; a value between the powers of ten gets no label."""
    if not (np.isfinite(value) and value > 0):
        return ""
    e = np.log10(value)
    if abs(e - round(e)) > 1e-9:
        return ""
    return "10" + str(int(round(e))).translate(_SUPERSCRIPT)


def _log_ticks(axis: Any) -> None:
    """Plain-text labels (:func:`_power_of_ten`) on a log ``axis``; minor ticks unlabelled."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    axis.set_major_formatter(FuncFormatter(_power_of_ten))
    axis.set_minor_formatter(NullFormatter())


def _new_figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save_png(fig: Figure, path: PathLike) -> None:
    """Render ``fig`` to PNG bytes without version/date metadata and write atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())
    log.debug("wrote %s (%d bytes)", os.fspath(path), buf.tell())


# --------------------------------------------------------------------------- figures


@_literal_text
def jerk_profiles(
    path: PathLike,
    cases: Sequence[tuple[str, ArrayLike, ArrayLike]],
    *,
    joint_names: Sequence[str] | None = None,
    title: str | None = None,
) -> None:
    """Plot the joint jerk profiles (third derivative of q) of one or more trajectories.

    One subplot per case, stacked vertically; one line per joint.

    Parameters
    ----------
    path : str or os.PathLike
        Output PNG file (written atomically).
    cases : list of (label, t, jerk)
        ``label`` : str, the subplot title; ``t`` : (K,) float, s, non-decreasing;
        ``jerk`` : (K, n) float, rad/s³. Every case must have the same number of joints n.
    joint_names : list of str, optional
        n legend labels; default ``q1 .. qn``.
    title : str, optional
        Figure title.

    Raises
    ------
    InputError
        Empty ``cases``, wrong shapes, NaN/inf, decreasing ``t``, or a joint_names length
        that does not match n.
    """
    path = _check_path(path)
    title = _check_title(title)
    items = _entries(cases, "cases", 3, "(label, t (K,) s, jerk (K, n) rad/s^3)")
    if not items:
        raise InputError("needs at least one case", field="cases")
    checked: list[tuple[str, FloatArray, FloatArray]] = []
    n_joints: int | None = None
    for i, (label, t, jerk) in enumerate(items):
        label = _label(label, f"cases[{i}].label")
        who = f"case {label!r}"
        t = _array(t, f"cases[{i}].t", "(K,)", f"{who} t")
        jerk = _array(jerk, f"cases[{i}].jerk", "(K, n)", f"{who} jerk")
        if jerk.shape[0] != t.shape[0]:
            raise InputError(
                f"{who} jerk has {jerk.shape[0]} rows but t has {t.shape[0]} samples",
                field=f"cases[{i}].jerk",
            )
        if t.shape[0] < 2:
            raise InputError(f"{who} t needs at least 2 samples", field=f"cases[{i}].t")
        steps = np.diff(t)
        if np.any(steps < 0):
            k = int(np.argmax(steps < 0)) + 1
            raise InputError(
                f"{who} t must be non-decreasing (t[{k}] = {t[k]:g} < t[{k - 1}] = {t[k - 1]:g})",
                field=f"cases[{i}].t",
            )
        if n_joints is None:
            n_joints = jerk.shape[1]
        elif jerk.shape[1] != n_joints:
            raise InputError(
                f"{who} jerk has {jerk.shape[1]} joints, cases[0] has {n_joints}",
                field=f"cases[{i}].jerk",
            )
        checked.append((label, t, jerk))
    assert n_joints is not None
    if joint_names is None:
        names = [f"q{j + 1}" for j in range(n_joints)]
    else:
        names = [str(x) for x in joint_names]
        if isinstance(joint_names, str) or len(names) != n_joints:
            raise InputError(
                f"must hold {n_joints} names (one per joint)",
                field="joint_names",
                value=joint_names,
            )

    fig = _new_figure(8.0, 0.8 + 2.4 * len(checked))
    axes = fig.subplots(len(checked), 1, squeeze=False)[:, 0]
    colors = [f"C{j % 10}" for j in range(n_joints)]
    for ax, (label, t, jerk) in zip(axes, checked, strict=True):
        for j in range(n_joints):
            ax.plot(t, jerk[:, j], color=colors[j], lw=1.2, label=names[j])
        ax.set_title(label)
        ax.set_ylabel("jerk [rad/s³]")
        ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="0.5", lw=0.6)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", ncols=min(n_joints, 6), fontsize="small", framealpha=0.8)
    if title:
        fig.suptitle(title)
    _save_png(fig, path)


_VIA_MARKERS = ("X", "D", "s", "^", "P", "v")


@_literal_text
def cloud_map(
    path: PathLike,
    clouds: Sequence[tuple[str, ArrayLike, Color]],
    paths: Sequence[tuple[str, ArrayLike, Color]],
    vias: Sequence[tuple[str, ArrayLike]] = (),
    *,
    view: Literal["top", "iso"] = "top",
    title: str | None = None,
    max_points: int = 20000,
) -> None:
    """Map of the workcell point clouds with tool paths and via points.

    Parameters
    ----------
    path : str or os.PathLike
        Output PNG file (written atomically).
    clouds : list of (name, points, color)
        ``points`` : (N, 3) float, m, world frame; ``color`` : matplotlib color.
    paths : list of (label, xyz, color)
        ``xyz`` : (K, 3) float, m; drawn as a line with small markers.
    vias : list of (label, xyz), optional
        ``xyz`` : (p, 3) float, m; drawn as big black markers, one shape and one legend
        entry per set. Clouds are named at their centroid instead of in the legend.
    view : {"top", "iso"}
        ``"top"``: x-y scatter with equal aspect; ``"iso"``: 3-D axes at elevation 25°,
        azimuth -60° with a box aspect equal to the data ranges (equal scale on x, y, z).
    title : str, optional
        Figure title.
    max_points : int
        Clouds with more points than this in total are subsampled (seeded, proportionally
        per cloud) to at most about this many.

    Raises
    ------
    InputError
        Wrong shapes, NaN/inf, bad colors, an unknown ``view``, or nothing to draw.
    """
    path = _check_path(path)
    title = _check_title(title)
    if view not in ("top", "iso"):
        raise InputError("view must be 'top' or 'iso'", field="view", value=view)
    max_points = _positive_int(max_points, "max_points")
    cl = _point_sets(clouds, "clouds", "cloud")
    pa = _point_sets(paths, "paths", "path", min_points=1)
    vi = _point_sets(vias, "vias", "via", with_color=False, min_points=1)
    if not any(p.shape[0] for _, p, _ in cl) and not pa and not vi:
        raise InputError("nothing to draw: clouds, paths and vias are all empty")

    picks = _subsample([p.shape[0] for _, p, _ in cl], max_points)
    cl = [(n, p[k], c) for (n, p, c), k in zip(cl, picks, strict=True)]
    total = sum(p.shape[0] for _, p, _ in cl)
    log.debug("cloud_map: %d cloud points drawn (max_points=%d)", total, max_points)
    # Marker size shrinks as the density grows, so dense clouds do not turn into blobs.
    s_cloud = float(np.clip(20000.0 / max(total, 1), 1.0, 8.0))

    allpts = np.concatenate(
        [p for _, p, _ in cl] + [p for _, p, _ in pa] + [p for _, p, _ in vi], axis=0
    )
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)

    if view == "top":
        fig = _new_figure(8.0, 7.0)
        ax = fig.add_subplot()
        for name, pts, color in cl:
            if pts.shape[0]:
                ax.scatter(
                    pts[:, 0],
                    pts[:, 1],
                    s=s_cloud,
                    c=color,
                    marker="o",
                    linewidths=0,
                    rasterized=True,
                )
                c = pts.mean(axis=0)
                ax.annotate(
                    name,
                    (c[0], c[1]),
                    ha="center",
                    va="center",
                    fontsize="small",
                    fontweight="bold",
                    zorder=6,
                )
        for label, xyz, color in pa:
            ax.plot(xyz[:, 0], xyz[:, 1], color=color, lw=1.6, marker="o", ms=2.5, label=label)
        for k, (label, xyz, _) in enumerate(vi):
            ax.scatter(
                xyz[:, 0],
                xyz[:, 1],
                s=80,
                marker=_VIA_MARKERS[k % len(_VIA_MARKERS)],
                c="k",
                edgecolors="w",
                linewidths=0.8,
                zorder=5,
                label=label,
            )
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
    else:
        fig = _new_figure(8.0, 7.0)
        ax = fig.add_subplot(projection="3d")
        # Draw in call order (clouds, then paths, then vias) so paths stay visible.
        ax.computed_zorder = False
        for name, pts, color in cl:
            if pts.shape[0]:
                ax.scatter(
                    pts[:, 0],
                    pts[:, 1],
                    pts[:, 2],
                    s=s_cloud,
                    c=color,
                    marker="o",
                    linewidths=0,
                    depthshade=False,
                    rasterized=True,
                )
                c = pts.mean(axis=0)
                ax.text(
                    c[0],
                    c[1],
                    float(pts[:, 2].max()) + 0.05,
                    name,
                    fontsize="small",
                    fontweight="bold",
                    ha="center",
                )
        for label, xyz, color in pa:
            ax.plot(
                xyz[:, 0],
                xyz[:, 1],
                xyz[:, 2],
                color=color,
                lw=1.6,
                marker="o",
                ms=2.5,
                label=label,
            )
        for k, (label, xyz, _) in enumerate(vi):
            ax.scatter(
                xyz[:, 0], xyz[:, 1], xyz[:, 2], s=80, c="k", depthshade=False, label=label,
                marker=_VIA_MARKERS[k % len(_VIA_MARKERS)],
            )  # fmt: skip
        span = np.maximum(hi - lo, 1e-3 * max(float(np.max(hi - lo)), 1e-3))
        pad = 0.02 * span
        ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
        ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.set_zlim(lo[2] - pad[2], hi[2] + pad[2])
        ax.set_box_aspect(tuple(float(x) for x in span + 2 * pad))
        ax.view_init(elev=25, azim=-60)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        leg = ax.legend(loc="best", fontsize="small", framealpha=0.8)
        for h in leg.legend_handles:
            if h is not None and hasattr(h, "set_sizes"):
                h.set_sizes([30.0])
    if title:
        ax.set_title(title)
    _save_png(fig, path)


def non_dominated(points: ArrayLike) -> NDArray[np.intp]:
    """Indices of the non-dominated rows of ``points`` (both columns minimised), by time.

    A row is dominated when another row is no worse in both columns and better in one;
    of exact duplicates one is kept.

    Parameters
    ----------
    points : (M, 2) float
        (execution time s, jerk integral rad²/s⁵) per candidate.

    Returns
    -------
    (P,) int
        Row indices of the front, sorted by increasing time (so by decreasing jerk).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    best = np.inf
    keep = []
    for i in order:
        if pts[i, 1] < best:
            keep.append(int(i))
            best = pts[i, 1]
    return np.asarray(keep, dtype=np.intp)


@_literal_text
def pareto_front(
    path: PathLike,
    front: ArrayLike,
    marked: Sequence[tuple[str, float, float]] = (),
    *,
    title: str | None = None,
) -> FloatArray:
    """Plot a time-jerk Pareto front: all points, the non-dominated staircase, marked points.

    The front is recomputed from everything plotted: the non-dominated filter runs on the
    union of ``front`` (every evaluated candidate given) and the ``marked`` plans, so no
    plotted point can lie below the staircase. A marked plan on the front is one of its
    points.

    Parameters
    ----------
    path : str or os.PathLike
        Output PNG file (written atomically).
    front : (M, 2) float
        Columns: execution time (s) and jerk integral (rad²/s⁵), both minimised.
    marked : list of (label, time, jerk), optional
        Annotated points (e.g. the solutions chosen for three weights α); time in s, jerk
        integral in rad²/s⁵.
    title : str, optional
        Axes title.

    Returns
    -------
    (P, 2) float
        The plotted front (time s, jerk rad²/s⁵), by increasing time.

    Notes
    -----
    The jerk axis is logarithmic when every jerk value is positive and they span more than
    two decades.

    Raises
    ------
    InputError
        Wrong shape, NaN/inf, an empty front, or a malformed ``marked`` entry.
    """
    path = _check_path(path)
    title = _check_title(title)
    pts = _array(front, "front", "(M, 2)")
    if pts.shape[0] == 0:
        raise InputError("needs at least one point, got shape (0, 2)", field="front")
    marks: list[tuple[str, float, float]] = []
    for i, item in enumerate(_entries(marked, "marked", 3, "(label, time s, jerk rad^2/s^5)")):
        label = _label(item[0], f"marked[{i}].label")
        tj = _array([item[1], item[2]], f"marked[{i}]", "(2,)", f"marked {label!r} (time, jerk)")
        marks.append((label, float(tj[0]), float(tj[1])))

    union = np.concatenate([pts, np.array([[m[1], m[2]] for m in marks]).reshape(-1, 2)])
    nd = union[non_dominated(union)]
    fig = _new_figure(7.0, 5.0)
    ax = fig.add_subplot()
    # the candidates as rings over everything: where one is on the front (NSGA-II's own
    # front is all non-dominated), its ring shows around the front's dot, not under it
    ax.scatter(
        pts[:, 0], pts[:, 1], s=42, facecolors="none", edgecolors="0.3", linewidths=0.9,
        zorder=5, label=f"candidates ({pts.shape[0]})",
    )  # fmt: skip
    ax.step(
        nd[:, 0],
        nd[:, 1],
        where="post",
        color="C0",
        lw=1.5,
        label=f"non-dominated ({nd.shape[0]}, of candidates and marked plans)",
    )
    ax.scatter(nd[:, 0], nd[:, 1], s=14, c="C0", zorder=3)
    for k, (label, tm, jk) in enumerate(marks):
        ax.scatter(
            [tm],
            [jk],
            s=90,
            marker="*",
            c=f"C{(k + 1) % 10}",
            edgecolors="k",
            linewidths=0.6,
            zorder=6,
        )
        ax.annotate(
            label,
            (tm, jk),
            xytext=(8, 8),
            textcoords="offset points",
            fontsize="small",
            arrowprops={"arrowstyle": "-", "lw": 0.6},
            bbox={"boxstyle": "round,pad=0.2", "fc": "w", "ec": "0.7", "alpha": 0.9},
        )
    yall = np.concatenate([pts[:, 1], np.array([m[2] for m in marks])])
    if np.all(yall > 0) and yall.max() / yall.min() > 100.0:
        ax.set_yscale("log")
        _log_ticks(ax.yaxis)
    ax.set_xlabel("execution time [s]")
    ax.set_ylabel("jerk integral [rad²/s⁵]")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(loc="upper right", fontsize="small")
    if title:
        ax.set_title(title)
    _save_png(fig, path)
    return nd


@_literal_text
def gantt(
    path: PathLike,
    rows: Sequence[tuple[str, str, str, float, float]],
    end_s: float,
    *,
    title: str | None = None,
    robots: Sequence[str] | None = None,
) -> None:
    """A Gantt chart of a multi-robot cycle, one lane per robot, written as PNG.

    Parameters
    ----------
    path : str or os.PathLike
    rows : list of (robot, kind, label, t0, t1)
        ``kind`` is ``"move"`` (drawn solid, labelled), ``"wait"`` (hatched, with its
        reason) or ``"hold"`` (light: at the last station to the end); times in s.
    end_s : float, s — the cycle time (a dashed line).
    title : str, optional
    robots : the lanes from the top, optional: the cell's robots in its order, so that
        every chart of a cell shows them alike (default: the rows' robots by name)
    """
    path = _check_path(path)
    title = _check_title(title)
    named = list(dict.fromkeys(r for r, *_ in rows))
    lanes = list(robots) if robots is not None else sorted(named)
    robots = lanes + [r for r in named if r not in lanes]
    if not robots:
        raise InputError("rows must hold at least one (robot, kind, label, t0, t1)", field="rows")
    for i, row in enumerate(rows):
        if len(row) != 5 or row[1] not in ("move", "wait", "hold"):
            raise InputError("expected (robot, move|wait|hold, label, t0, t1)", field=f"rows[{i}]")
        if not (np.isfinite(row[3]) and np.isfinite(row[4]) and row[4] >= row[3]):
            raise InputError("times must be finite with t1 >= t0", field=f"rows[{i}]")
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig = _new_figure(9.0, 1.6 + 0.8 * len(robots))
    ax = fig.add_subplot()
    style: dict[str, tuple[str, float, str | None]] = {
        "move": ("tab:blue", 0.85, None),
        "wait": ("tab:orange", 0.5, "//"),
        "hold": ("0.85", 1.0, None),
    }
    labelled = []
    for robot, kind, label, t0, t1 in rows:
        y = len(robots) - 1 - robots.index(robot)
        color, alpha, hatch = style[kind]
        ax.barh(
            y, t1 - t0, left=t0, height=0.6, edgecolor="k", linewidth=0.5, color=color,
            alpha=alpha, hatch=hatch,
        )  # fmt: skip
        if kind != "hold" and t1 > t0:
            labelled.append((kind, label, t0, t1, y))
    ax.axvline(end_s, color="k", linestyle="--", linewidth=1)
    ax.set_yticks(range(len(robots)), robots[::-1])
    ax.set_xlim(0.0, end_s * 1.02)
    ax.set_ylim(-0.7, len(robots) - 0.1)
    ax.set_xlabel("cell time (s)")
    handles = [
        Patch(facecolor="tab:blue", alpha=0.85, edgecolor="k", label="move"),
        Patch(facecolor="tab:orange", alpha=0.5, hatch="//", edgecolor="k", label="wait (why)"),
        Patch(facecolor="0.85", edgecolor="k", label="at its last station"),
        Line2D([], [], color="k", linestyle="--", label=f"cycle time {end_s:.2f} s"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=8, frameon=False)
    # Labels inside their bars where they fit, else above them (at alternating heights, so
    # that neighbours do not overlap) with the duration inside: never clipped.
    fig.canvas.draw()  # the layout, so that bar widths in pixels are known
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    above = 0
    for kind, label, t0, t1, y in labelled:
        x0, x1 = (ax.transData.transform((t, 0.0))[0] for t in (t0, t1))
        color = "white" if kind == "move" else "k"
        txt = ax.text(0.5 * (t0 + t1), y, label, ha="center", va="center", fontsize=7, color=color)
        if txt.get_window_extent(renderer).width <= (x1 - x0) - 4:
            continue
        # too narrow: the label above the bar, the duration inside where it fits
        txt.set_text(f"{t1 - t0:.2f} s")
        if txt.get_window_extent(renderer).width > (x1 - x0) - 2:
            txt.set_text("")
        dy = 0.33 + 0.17 * (above % 2)
        above += 1
        # kept inside the axes: from the bar's start near the left end, to its end near the right
        x, ha = 0.5 * (t0 + t1), "center"
        if x < 0.15 * end_s:
            x, ha = t0, "left"
        elif x > 0.85 * end_s:
            x, ha = t1, "right"
        ax.text(x, y + dy, label, ha=ha, va="bottom", fontsize=6, color="k")
    ax.set_title(title or f"Cycle: {end_s:.2f} s")
    _save_png(fig, path)
