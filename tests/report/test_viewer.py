"""Tests of cloudtraj.report.viewer: the HTML itself, and a real render in headless Chromium.

The browser test drives Debian's ``/usr/bin/chromium`` over the DevTools protocol on a
pipe (``--remote-debugging-pipe``: commands on fd 3, replies on fd 4), so it needs no
Python package beyond the standard library. It is skipped when Chromium is absent, except
under ``CI`` where a missing browser fails (``.ci/install_browser.sh`` installs it).
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import select
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cloudtraj.errors import InputError
from cloudtraj.report.viewer import DIV_ID, write_viewer

CHROMIUM = "/usr/bin/chromium"
_CI = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


# --------------------------------------------------------------------------- synthetic scene


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _scene(
    rng: np.random.Generator, n_frames: int = 10, n_bodies: int = 3, body_points: int = 500
) -> dict[str, Any]:
    press = rng.uniform([1.0, -1.0, 0.0], [2.0, 0.0, 1.5], (4000, 3))
    conveyor = rng.uniform([-1.0, 1.0, 0.0], [0.0, 2.0, 1.0], (3000, 3))
    s = np.linspace(0.0, 1.0, 60)[:, None]
    path = (1 - s) * np.array([1.5, -0.5, 1.6]) + s * np.array([-0.5, 1.5, 1.2])
    bodies = [
        (f"link{b}", rng.uniform(-0.1, 0.1, (body_points, 3)) + [0.3 * b, 0.0, 0.5], f"C{b}")
        for b in range(n_bodies)
    ]
    poses = np.tile(np.eye(4), (n_frames, n_bodies, 1, 1))
    for f, a in enumerate(np.linspace(0.0, np.pi / 2, n_frames)):
        poses[f, :, :3, :3] = _rz(a)
        poses[f, :, :3, 3] = [0.2, 0.1, 0.0]
    return {
        "clouds": [("press", press, "gray"), ("conveyor", conveyor, (0.55, 0.27, 0.07))],
        "trajectories": [("tool path", path, "red")],
        "animation": {"bodies": bodies, "poses": poses, "times": np.linspace(0, 1.8, n_frames)},
    }


# --------------------------------------------------------------------------- the HTML file


def _plot_call(text: str) -> str:
    """The page's own script: from the ``Plotly.newPlot`` call on (after the bundle)."""
    i = text.rfind("Plotly.newPlot(")
    assert i > 0, "no Plotly.newPlot call in the HTML"
    return text[i:]


def test_viewer_html_is_self_contained(tmp_path: Path, rng: np.random.Generator) -> None:
    out = tmp_path / "sub" / "viewer.html"
    write_viewer(out, title="Cell <A> & B", **_scene(rng))
    text = out.read_text(encoding="utf-8")
    assert re.match(r"\s*(<!doctype html>\s*)?<html>", text, flags=re.I)
    assert "<title>Cell &lt;A&gt; &amp; B</title>" in text
    assert f'id="{DIV_ID}"' in text
    # plotly.js is inline: no external script, stylesheet or module import.
    srcs = re.findall(r"<script\b[^>]*\bsrc\s*=\s*[\"']?([^\"' >]+)", text, flags=re.I)
    assert srcs == []
    assert not re.search(r"<link\b[^>]*href\s*=\s*[\"']?https?://", text, flags=re.I)
    script = _plot_call(text)
    has_frames, has_marker = "Plotly.addFrames" in script, "data-rendered" in script
    assert has_frames
    assert has_marker
    assert len(text) > 1_000_000  # the plotly.js bundle itself
    # no temp file left next to the output
    assert [p.name for p in out.parent.iterdir()] == ["viewer.html"]


def test_viewer_is_deterministic(tmp_path: Path) -> None:
    a, b = tmp_path / "a.html", tmp_path / "b.html"
    write_viewer(a, **_scene(np.random.default_rng(3)))
    write_viewer(b, **_scene(np.random.default_rng(3)))
    assert a.read_bytes() == b.read_bytes()


def test_viewer_size_for_40_frames(tmp_path: Path, rng: np.random.Generator) -> None:
    scene = _scene(rng, n_frames=40, n_bodies=8, body_points=2000)
    big = rng.uniform(-2.0, 2.0, (100_000, 3))
    scene["clouds"] = [*scene["clouds"], ("big", big, "#336699")]
    out = tmp_path / "big.html"
    write_viewer(out, **scene)
    size = out.stat().st_size
    assert size < 15e6, f"viewer is {size / 1e6:.1f} MB"


def test_viewer_without_animation(tmp_path: Path, rng: np.random.Generator) -> None:
    scene = _scene(rng)
    out = tmp_path / "static.html"
    write_viewer(out, clouds=scene["clouds"], trajectories=scene["trajectories"])
    script = _plot_call(out.read_text(encoding="utf-8"))
    has_frames, has_slider = "Plotly.addFrames" in script, '"sliders"' in script
    assert not has_frames
    assert not has_slider


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (
            lambda s: s["clouds"].append(("bad", np.zeros((4, 2)), "red")),
            r"field 'clouds\[2\]\.points': cloud 'bad' must have shape \(N, 3\), got \(4, 2\)",
        ),
        (
            lambda s: s["trajectories"].append(("p", np.full((3, 3), np.nan), "red")),
            r"field 'trajectories\[1\]\.points': trajectory 'p' contains NaN or inf "
            r"at index \(0, 0\)",
        ),
        (
            lambda s: s["clouds"].append(("c", np.zeros((4, 3)), "notacolor")),
            r"field 'clouds\[2\]\.color': cloud 'c': not a valid color \(got 'notacolor'\)",
        ),
        (
            lambda s: s["animation"].update(poses=s["animation"]["poses"][:, :2]),
            r"field 'animation\.poses': has 2 bodies on axis 1 but animation\.bodies has 3",
        ),
        (
            lambda s: s["animation"].update(times=s["animation"]["times"][::-1]),
            r"field 'animation\.times': must be strictly increasing "
            r"\(times\[1\] = 1\.6 <= times\[0\] = 1\.8\)",
        ),
        (
            lambda s: s["animation"]["poses"].__setitem__((4, 1, 0, 0), 2.0),
            r"pose of body 1 \('link1'\) at frame 4 is not a rigid transform",
        ),
        (lambda s: s["animation"].pop("times"), r"missing key\(s\) \['times'\]"),
        (
            lambda s: s["animation"]["poses"].__setitem__((0, 0, 0, 3), np.inf),
            r"field 'animation\.poses': contains NaN or inf at index \(0, 0, 0, 3\)",
        ),
    ],
)
def test_viewer_bad_input(
    tmp_path: Path, rng: np.random.Generator, mutate: Any, match: str
) -> None:
    scene = _scene(rng)
    scene["clouds"] = list(scene["clouds"])
    scene["trajectories"] = list(scene["trajectories"])
    mutate(scene)
    out = tmp_path / "v.html"
    with pytest.raises(InputError, match=match):
        write_viewer(out, **scene)
    assert not out.exists()


def test_viewer_nothing_to_show(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nothing to show"):
        write_viewer(tmp_path / "v.html", clouds=[], trajectories=[])


# --------------------------------------------------------------------------- headless Chromium


class DevTools:
    """Minimal Chrome DevTools protocol client over ``--remote-debugging-pipe``."""

    def __init__(self, argv: list[str]) -> None:
        # Move every pipe end above fd 10 (close-on-exec), so that the dup2 onto 3 and 4
        # in the child cannot clobber one of them.
        def _high(fd: int) -> int:
            new = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
            os.close(fd)
            return new

        to_chrome_r, self._to_chrome = (_high(fd) for fd in os.pipe())
        self._from_chrome, from_chrome_w = (_high(fd) for fd in os.pipe())

        def _fds() -> None:  # in the child: fd 3 = commands in, fd 4 = replies out
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=_fds,
            close_fds=False,  # fds 3 and 4 (inheritable after dup2) must survive the exec
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buf = b""
        self._next_id = 0
        self.events: list[dict[str, Any]] = []

    def _read_message(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no DevTools message from chromium in time")
            ready, _, _ = select.select([self._from_chrome], [], [], left)
            if ready:
                chunk = os.read(self._from_chrome, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the pipe (exit {self.proc.poll()})")
                self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)  # type: ignore[no-any-return]

    def call(
        self,
        method: str,
        params: dict[str, Any] | None = None,
        *,
        session: str | None = None,
        timeout: float = 30.0,
    ) -> dict[str, Any]:
        self._next_id += 1
        msg: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session is not None:
            msg["sessionId"] = session
        os.write(self._to_chrome, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})  # type: ignore[no-any-return]
            if "method" in reply:
                self.events.append(reply)

    def evaluate(self, session: str, expr: str, *, await_promise: bool = False) -> Any:
        res = self.call(
            "Runtime.evaluate",
            {"expression": expr, "returnByValue": True, "awaitPromise": await_promise},
            session=session,
        )
        if "exceptionDetails" in res:
            raise AssertionError(f"evaluating {expr!r} threw: {res['exceptionDetails']}")
        return res["result"].get("value")

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                try:
                    self.call("Browser.close", timeout=5.0)
                except (OSError, RuntimeError, TimeoutError):
                    pass
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=10)
        finally:
            for fd in (self._to_chrome, self._from_chrome):
                try:
                    os.close(fd)
                except OSError:
                    pass


def _console_errors(events: list[dict[str, Any]]) -> list[str]:
    errors = []
    for ev in events:
        method, params = ev.get("method"), ev.get("params", {})
        if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            args = params.get("args", [])
            errors.append("console.error: " + " ".join(str(a.get("value", a)) for a in args))
        elif method == "Runtime.exceptionThrown":
            det = params.get("exceptionDetails", {})
            errors.append("exception: " + str(det.get("exception", {}).get("description", det)))
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            errors.append(
                f"log ({entry.get('source')}): {entry.get('text')} {entry.get('url', '')}"
            )
    return errors


@pytest.fixture()
def chromium() -> str:
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        if _CI:
            pytest.fail(f"{CHROMIUM} is missing under CI: run .ci/install_browser.sh first")
        pytest.skip(f"{CHROMIUM} is not installed (run .ci/install_browser.sh); CI is not set")
    return CHROMIUM


def test_viewer_renders_in_headless_chromium(
    tmp_path: Path, rng: np.random.Generator, chromium: str
) -> None:
    scene = _scene(rng)
    out = tmp_path / "viewer.html"
    write_viewer(out, **scene)
    profile = tmp_path / "chromium-profile"
    argv = [
        chromium,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        # WebGL on the CPU: Chromium no longer falls back to SwiftShader silently.
        "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader",
        "--disable-quic",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-extensions",
        "--disable-dev-shm-usage",
        "--window-size=1200,900",
        f"--user-data-dir={profile}",
        "--remote-debugging-pipe",
        "about:blank",
    ]
    dt = DevTools(argv)
    try:
        targets = dt.call("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        session = dt.call("Target.attachToTarget", {"targetId": page["targetId"], "flatten": True})[
            "sessionId"
        ]
        for domain in ("Runtime.enable", "Log.enable", "Page.enable"):
            dt.call(domain, session=session)
        nav = dt.call("Page.navigate", {"url": out.as_uri()}, session=session)
        assert "errorText" not in nav, nav

        rendered = None
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            rendered = dt.evaluate(
                session, "document.body && document.body.getAttribute('data-rendered')"
            )
            if rendered is not None:
                break
            time.sleep(0.2)
        errors = _console_errors(dt.events)
        assert rendered is not None, f"viewer never rendered; console errors: {errors}"
        n_traces = len(scene["clouds"]) + len(scene["trajectories"]) + 1
        assert rendered == str(n_traces)
        n_frames = len(scene["animation"]["times"])
        assert dt.evaluate(session, "document.body.getAttribute('data-frames')") == str(n_frames)
        assert dt.evaluate(session, "document.body.getAttribute('data-webgl')") == "1"
        # Query the DOM in the page (never pull the 5 MB document into an assert).
        n_svg = dt.evaluate(session, f"document.querySelectorAll('#{DIV_ID} .main-svg').length")
        assert n_svg >= 1
        n_canvas = dt.evaluate(
            session, f"document.querySelectorAll('#{DIV_ID} .gl-container canvas').length"
        )
        assert n_canvas >= 1
        assert dt.evaluate(session, "document.querySelectorAll('.slider-container').length") == 1
        assert dt.evaluate(session, "document.title") == "cloudtraj viewer"
        no_webgl = dt.evaluate(
            session,
            f"document.getElementById('{DIV_ID}').innerText.includes('WebGL is not supported')",
        )
        assert no_webgl is False

        # Jump to the last frame: the moving trace must hold the posed body points.
        last = dt.evaluate(
            session,
            f"""(async () => {{
                const gd = document.getElementById('{DIV_ID}');
                await Plotly.animate(gd, ['f{n_frames - 1}'], {{mode: 'immediate',
                    frame: {{duration: 0, redraw: true}}, transition: {{duration: 0}}}});
                const tr = gd._fullData[gd._fullData.length - 1];  // decoded, as drawn
                return [Array.from(tr.x), Array.from(tr.y), Array.from(tr.z)];
            }})()""",
            await_promise=True,
        )
        got = np.array(last, dtype=np.float64).T  # (P, 3): all bodies, 300 points each
        anim = scene["animation"]
        n_body = [min(300, len(b[1])) for b in anim["bodies"]]
        assert got.shape == (sum(n_body), 3)
        start = 0
        for (_, pts, _), n, pose in zip(anim["bodies"], n_body, anim["poses"][-1], strict=True):
            world = pts @ pose[:3, :3].T + pose[:3, 3]
            part = got[start : start + n]
            start += n
            # every drawn point is one of the body's points posed at the last frame
            d = np.linalg.norm(part[:, None, :] - world[None, :, :], axis=-1).min(axis=1)
            assert d.max() < 1e-5, d.max()

        time.sleep(0.5)  # let late errors arrive
        dt.evaluate(session, "1")
        errors = _console_errors(dt.events)
        assert errors == [], errors
    finally:
        dt.close()
    shutil.rmtree(profile, ignore_errors=True)
