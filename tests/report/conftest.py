"""Headless Chromium for the report tests: a minimal DevTools client over a pipe.

The browser tests drive Debian's ``/usr/bin/chromium`` over the DevTools protocol on a
pipe (``--remote-debugging-pipe``: commands on fd 3, replies on fd 4), so they need no
Python package beyond the standard library. They are skipped when Chromium is absent,
except under ``CI`` where a missing browser fails (``.ci/install_browser.sh`` installs it).
"""

from __future__ import annotations

import fcntl
import json
import os
import select
import shutil
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = "/usr/bin/chromium"
_CI = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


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


class Page:
    """One page of a running headless Chromium, opened on a local file."""

    def __init__(self, dt: DevTools, session: str) -> None:
        self.dt, self.session = dt, session

    def eval(self, expr: str, *, await_promise: bool = False) -> Any:
        """The value of a JavaScript expression in the page (JSON-serialisable)."""
        return self.dt.evaluate(self.session, expr, await_promise=await_promise)

    def wait_for(self, expr: str, timeout: float = 60.0) -> Any:
        """Poll ``expr`` until it is not null; fail with the console errors otherwise."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.eval(expr)
            if value is not None:
                return value
            time.sleep(0.2)
        raise AssertionError(f"{expr!r} stayed null; console errors: {self.errors()}")

    def errors(self) -> list[str]:
        """Console errors and exceptions so far (after a short settle)."""
        return _console_errors(self.dt.events)


def chromium_argv(chromium: str, profile: Path) -> list[str]:
    return [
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


@pytest.fixture()
def open_page(chromium: str, tmp_path: Path) -> Iterator[Callable[[Path], Page]]:
    """A function that opens a local file in one headless Chromium, closed at teardown."""
    profile = tmp_path / "chromium-profile"
    state: dict[str, DevTools] = {}

    def _open(path: Path) -> Page:
        if "dt" not in state:
            state["dt"] = DevTools(chromium_argv(chromium, profile))
        dt = state["dt"]
        targets = dt.call("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        session = dt.call("Target.attachToTarget", {"targetId": page["targetId"], "flatten": True})[
            "sessionId"
        ]
        for domain in ("Runtime.enable", "Log.enable", "Page.enable"):
            dt.call(domain, session=session)
        nav = dt.call("Page.navigate", {"url": path.as_uri()}, session=session)
        assert "errorText" not in nav, nav
        return Page(dt, session)

    try:
        yield _open
    finally:
        if "dt" in state:
            state["dt"].close()
        shutil.rmtree(profile, ignore_errors=True)
