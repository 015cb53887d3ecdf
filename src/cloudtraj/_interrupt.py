"""Ctrl-C and SIGTERM, obeyed at any moment: one mechanism for the CLI, the search and the
processes they fork.

A signal handler that only raises ``KeyboardInterrupt`` is not enough. The exception is
raised wherever the main thread happens to be, and some places swallow it: a ctypes
callback (llvmlite's, during numba's compilation) or a finaliser prints "Exception
ignored" and carries on, a library's broad ``except`` takes it for an error. So a signal
is *recorded* as well as raised (:func:`pending`), and the record is sticky: every
:func:`check` after it raises :class:`Interrupted` again, so a swallowed interrupt
resurfaces at the next check (the search checks once per batch of candidates, a few ms
to a few hundred ms apart). Work that turns an interrupt into a result (the best
candidate so far, its files) runs inside :func:`deferred`, where checks wait.

A watchdog bounds the whole: :func:`handling` (the CLI) starts one at the first signal;
if the process still runs :data:`GRACE_S` later, it removes the temporary files of writes
in progress (:mod:`cloudtraj._io` writes through them) and ends the process at once with
the signal's exit code, 130 (SIGINT) or 143 (SIGTERM). That thread needs the GIL, which a
long compiled call may hold: a timer of the C library ends the process at :data:`HARD_S`
whatever it is doing (:func:`_arm_hard_exit`). A second signal ends it at once.

Forked workers call :func:`child_started` first: they die with their parent even when it
is killed outright (``PR_SET_PDEATHSIG``, then a check that the parent has not died
already), leave Ctrl-C to it, and let go of its stdout and stderr (a caller reading the
parent's pipe sees it close when the parent ends, not when its last worker does).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from types import FrameType

__all__ = [
    "GRACE_S",
    "Interrupted",
    "check",
    "child_started",
    "deferred",
    "exit_code",
    "handling",
    "pending",
    "stopping",
]

#: s after the first signal at which the watchdog ends a process that still runs
GRACE_S = 1.5
#: s after the first signal at which a timer of the C library ends it, GIL or not
HARD_S = 1.85
_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) or SIGTERM: a ``KeyboardInterrupt``, so code that handles Ctrl-C
    handles both; ``signum`` says which, :attr:`exit_code` the process's code."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return exit_code(self.signum)


def exit_code(signum: int | None = None) -> int:
    """The exit code of an interrupted command: 128 + the signal (130 SIGINT, 143
    SIGTERM); ``signum`` defaults to the signal received (else SIGINT)."""
    s = _state.signum if signum is None else signum
    return 128 + int(signal.SIGINT if s is None else s)


class _State:
    def __init__(self) -> None:
        self.signum: int | None = None  # the first signal received, sticky
        self.at = 0.0  # when (time.monotonic)
        self.defer = 0  # depth of deferred() blocks
        self.watchdog = False  # end the process GRACE_S after the first signal
        self.active = False  # inside handling(): checks raise
        self.lock = threading.Lock()


_state = _State()


def pending() -> int | None:
    """The signal received inside :func:`handling` (None: none); it stays readable after
    the block (the exit code), but checks raise inside it only."""
    return _state.signum


def stopping() -> bool:
    """True inside :func:`handling` once a signal was received there: the process ends
    next (the watchdog bounds it), so what remains is to write what is finished, not to
    wind down gracefully."""
    return _state.active and _state.signum is not None


def check() -> None:
    """Raise :class:`Interrupted` if a signal was received inside :func:`handling` (and
    outside :func:`deferred`)."""
    s = _state.signum
    if s is not None and _state.active and not _state.defer:
        raise Interrupted(s)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A block that an interrupt does not cut short (the watchdog still bounds it): the
    best-so-far's verification and its files. Checks inside it pass; the first signal
    received inside it is only recorded (the next check after the block raises)."""
    _state.defer += 1
    try:
        yield
    finally:
        _state.defer -= 1


def let_go() -> None:
    """What a process ending at once (``os._exit``) must let go of: its child processes
    started through multiprocessing (Dask's local workers, a pool's forked workers) and its
    named semaphores (:func:`release_semaphores`), in an order that leaves no trace.

    The children are first stopped (SIGSTOP), then the semaphores released, then the
    children killed (SIGKILL). Released first, a child still starting (unpickling its
    nanny's queues) met the missing semaphores and printed a ``FileNotFoundError``
    traceback on the caller's stream; killed first, the threads that react to a child's
    death (a Dask nanny closing its queues) unlinked semaphores while this one released
    them, and the exit could fall between such an unlink and its unregistering: the
    resource tracker then warned of a "leaked" semaphore that no longer existed (3 of 30
    batches interrupted while their cluster started). Stopped children neither run nor
    die until their semaphores are gone from the finalizer registry, so nothing reacts."""
    import signal as _signal

    mp = sys.modules.get("multiprocessing.process")
    pids: list[int] = []
    if mp is not None:
        with contextlib.suppress(Exception):
            pids = [p.pid for p in mp.active_children() if p.pid]
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, _signal.SIGSTOP)
    release_semaphores()
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, _signal.SIGKILL)


def release_semaphores() -> int:
    """Unlink the named semaphores this process made through multiprocessing (Dask's
    local cluster: each nanny's two queues hold three each) and tell the resource tracker,
    as their finalizers would at a normal exit: a process ended at once (``os._exit``)
    otherwise leaves them to the tracker, which warns "There appear to be 12 leaked
    semaphore objects". Only the semaphores' own finalizers run (no queue is joined, no
    pool waited for). Returns how many were released."""
    util = sys.modules.get("multiprocessing.util")
    sync = sys.modules.get("multiprocessing.synchronize")
    if util is None or sync is None:
        return 0
    cleanup = getattr(sync.SemLock, "_cleanup", None)
    done = 0
    for fin in list(getattr(util, "_finalizer_registry", {}).values()):
        if cleanup is not None and getattr(fin, "_callback", None) is cleanup:
            with contextlib.suppress(Exception):
                fin()  # sem_unlink and the tracker's unregister, once
                done += 1
    return done


def _end_now(signum: int) -> None:
    """Remove the temporary files of writes in progress and end the process."""
    import cloudtraj._io as _io

    _io.remove_temporaries()
    let_go()
    with contextlib.suppress(Exception):
        sys.stderr.write(f"error: interrupted ({signal.Signals(signum).name})\n")
        sys.stderr.flush()
    os._exit(exit_code(signum))


_HARD: list[object] = []  # the timer's ctypes objects, kept alive


def _arm_hard_exit(code: int, seconds: float) -> None:
    """``_exit(code)`` in ``seconds``, from a thread of the C library's own (a POSIX timer
    with SIGEV_THREAD whose function is ``_exit`` itself): it needs no GIL, so a long
    compiled call that holds it cannot delay the end (the watchdog thread, which tidies
    up first, needs it). Linux only; nothing happens where it is not available."""
    if sys.platform != "linux" or _HARD:
        return
    import ctypes

    class _SigVal(ctypes.Union):
        _fields_ = [("sival_int", ctypes.c_int), ("sival_ptr", ctypes.c_void_p)]

    class _Thread(ctypes.Structure):
        _fields_ = [("function", ctypes.c_void_p), ("attribute", ctypes.c_void_p)]

    class _Un(ctypes.Union):
        _fields_ = [("pad", ctypes.c_int * 12), ("thread", _Thread)]

    class _SigEvent(ctypes.Structure):  # struct sigevent (64 bytes on Linux)
        _fields_ = [
            ("value", _SigVal),
            ("signo", ctypes.c_int),
            ("notify", ctypes.c_int),
            ("un", _Un),
        ]

    class _TimeSpec(ctypes.Structure):
        _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]

    class _ITimerSpec(ctypes.Structure):
        _fields_ = [("interval", _TimeSpec), ("value", _TimeSpec)]

    with contextlib.suppress(OSError, AttributeError, TypeError):
        libc = ctypes.CDLL(None, use_errno=True)
        ev = _SigEvent()
        ev.notify = 2  # SIGEV_THREAD
        ev.value.sival_int = int(code)
        ev.un.thread.function = ctypes.cast(libc._exit, ctypes.c_void_p).value
        timer = ctypes.c_void_p()
        if libc.timer_create(1, ctypes.byref(ev), ctypes.byref(timer)) != 0:  # MONOTONIC
            return
        spec = _ITimerSpec()
        spec.value.sec = int(seconds)
        spec.value.nsec = int((seconds - int(seconds)) * 1e9)
        if libc.timer_settime(timer, 0, ctypes.byref(spec), None) == 0:
            _HARD.extend([libc, ev, timer, spec])


def _watch(signum: int, at: float) -> None:
    time.sleep(max(0.0, at + GRACE_S - time.monotonic()))
    _end_now(signum)


def _handler(signum: int, frame: FrameType | None) -> None:
    st = _state
    with st.lock:
        first = st.signum is None
        if first:
            st.signum, st.at = signum, time.monotonic()
    if not first:
        if st.watchdog:
            _end_now(st.signum or signum)  # a second signal: at once
        raise Interrupted(signum)
    if st.watchdog:
        _arm_hard_exit(exit_code(signum), HARD_S)
        threading.Thread(target=_watch, args=(signum, st.at), daemon=True).start()
    if st.defer:
        return  # recorded: the block finishes, the next check raises
    raise Interrupted(signum)


@contextlib.contextmanager
def handling(*, watchdog: bool = True) -> Iterator[None]:
    """While entered (main thread only), SIGINT and SIGTERM raise :class:`Interrupted`
    and are recorded for :func:`check`; with ``watchdog`` (the CLI) the process ends
    :data:`GRACE_S` after the first at the latest. Restores the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in _SIGNALS}
    old_hook = sys.unraisablehook
    st = _state
    st.signum, st.defer, st.watchdog, st.active = None, 0, watchdog, True
    for s in _SIGNALS:
        signal.signal(s, _handler)
    sys.unraisablehook = _quiet_unraisable(old_hook)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sys.unraisablehook = old_hook
        st.watchdog = st.active = False


def _quiet_unraisable(
    default: Callable[[sys.UnraisableHookArgs], object],
) -> Callable[[sys.UnraisableHookArgs], object]:
    """A ``sys.unraisablehook`` that keeps the interrupts it swallows silent: where a
    signal's exception cannot propagate (a ctypes callback, llvmlite's during numba's
    compilation; a finaliser) Python prints "Exception ignored ..." with a traceback; the
    signal is recorded already and resurfaces at the next :func:`check`, so that print
    says nothing true. Anything else goes to ``default``."""

    def hook(args: sys.UnraisableHookArgs) -> object:
        if isinstance(args.exc_value, KeyboardInterrupt) and _state.signum is not None:
            return None
        return default(args)

    return hook


def child_started(parent: int) -> None:
    """The first thing a forked worker does (``parent``: the pid that forked it).

    It is killed when its parent dies, however (``prctl(PR_SET_PDEATHSIG, SIGKILL)``; if
    the parent died before that took effect, it ends now); it ignores SIGINT (a Ctrl-C at
    the terminal reaches the whole group: the parent decides) and dies on SIGTERM; its
    stdout and stderr go to /dev/null, so it holds none of the caller's pipes.
    """
    _state.signum, _state.defer, _state.watchdog, _state.active = None, 0, False, False
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform == "linux":
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(0)
    fd = os.open(os.devnull, os.O_RDWR)
    for target in (1, 2):
        with contextlib.suppress(OSError):
            os.dup2(fd, target)
    os.close(fd)
