"""Real pipeline processes for the lifecycle benchmarks (failover, soak).

:class:`Pipeline` starts ``crowdtrack`` services (merger, tracker workers, ingest)
as named child processes on a loopback zenoh mesh (peer mode, every process
listening on its own free port and connecting to every other's, multicast
scouting off — what ``crowdtrack run`` does), with the benchmark's own session
on the mesh collecting the track stream and the services' Status reports. It
can kill -9 and restart a process by name, and read each process's resident
memory (:func:`rss_kib`). Every wait is on a condition with a deadline
(:meth:`Pipeline.wait_for`), never a fixed sleep.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from crowdtrack.errors import CrowdtrackError

__all__ = ["Mesh", "Pipeline", "births_rows", "forge", "log_tail", "rss_kib", "tracks_table",
           "wait_for_line"]


def forge(msg, **fields) -> bytes:
    """``msg`` (a crowdtrack message) encoded with ``fields`` replaced or added — well-formed
    msgpack, any content; a field set to ``...`` is removed (what a hostile client sends:
    ``crowdtrack bench failover``'s hostile scenario, tests/faults.py)."""
    from crowdtrack.wire.codec import encode

    wire = msg.to_wire()
    for k, v in fields.items():
        if v is ...:
            wire.pop(k, None)
        else:
            wire[k] = v
    return encode(wire)


def rss_kib(pid: int) -> int | None:
    """Resident memory (``VmRSS`` of ``/proc/PID/status``) of ``pid``, KiB; None if the
    process is gone (or is a zombie, which has no VmRSS line)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return None


def log_tail(path: Path, lines: int = 3) -> str:
    """The last ``lines`` lines of the log at ``path``, joined with `` | ``."""
    text = path.read_text(errors="replace").strip().splitlines() if path.is_file() else []
    return " | ".join(text[-lines:]) if text else "(no output)"


def wait_for_line(path: Path, needle: str, proc: subprocess.Popen, timeout: float,
                  others: dict[str, tuple[subprocess.Popen, Path]] | None = None) -> None:
    """Return once ``needle`` is in the log at ``path`` (a process saying it is ready);
    CrowdtrackError if ``proc`` (or one of ``others``, name -> (process, its log)) exits
    first or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while needle not in (path.read_text(errors="replace") if path.is_file() else ""):
        if proc.poll() is not None:
            raise CrowdtrackError(f"{path.stem} exited with {proc.returncode}: "
                                  f"{log_tail(path)}")
        for name, (p, log) in (others or {}).items():
            if p.poll() is not None:
                raise CrowdtrackError(f"{name} exited with {p.returncode}: {log_tail(log)}")
        if time.monotonic() > deadline:
            raise CrowdtrackError(f"{path.stem}: no {needle!r} after {timeout:g} s")
        time.sleep(0.05)


def births_rows(frame: np.ndarray, ids: np.ndarray, xy: np.ndarray,
                wh: np.ndarray) -> list[str]:
    """``frame,id,x,y,w,h`` lines (no header) of a births file from ground truth: each id
    at its first row, for ids first seen after frame 0 (those at frame 0 are the seeds);
    sorted by frame then id. Positions px to 1/1000, sizes px to 1/100."""
    frame, ids = np.asarray(frame), np.asarray(ids)
    if ids.size == 0:
        return []
    order = np.lexsort((frame, ids))
    first = order[np.r_[True, ids[order][1:] != ids[order][:-1]]]
    first = first[frame[first] > 0]
    first = first[np.lexsort((ids[first], frame[first]))]
    return [f"{frame[k]},{ids[k]},{xy[k, 0]:.3f},{xy[k, 1]:.3f},{wh[k, 0]:.2f},{wh[k, 1]:.2f}"
            for k in first]


def tracks_table(got: dict, *, ended: bool = False):
    """A :class:`crowdtrack.io.tables.Tracks` of Tracks messages ``{frame: message}``;
    rows of ended targets (state 3) left out unless ``ended``."""
    from crowdtrack.io.tables import Tracks
    from crowdtrack.wire.messages import STATES

    fr, ids, xy, wh, sc, st = [], [], [], [], [], []
    for f in sorted(got):
        m = got[f]
        keep = np.ones(len(m), bool) if ended else m.state != 3
        fr.append(np.full(int(keep.sum()), f, np.int64))
        ids.append(m.ids[keep])
        xy.append(np.column_stack([m.x[keep], m.y[keep]]))
        wh.append(np.column_stack([m.w[keep], m.h[keep]]))
        sc.append(m.score[keep].astype(np.float64))
        st.append(m.state[keep])
    if not fr:
        z = np.zeros(0)
        return Tracks(frame=z.astype(np.int64), ids=z.astype(np.int64), xy=z.reshape(0, 2),
                      wh=z.reshape(0, 2), score=z, state=np.zeros(0, object))
    names = np.asarray(STATES, dtype=object)
    return Tracks(frame=np.concatenate(fr), ids=np.concatenate(ids),
                  xy=np.concatenate(xy).reshape(-1, 2), wh=np.concatenate(wh).reshape(-1, 2),
                  score=np.concatenate(sc), state=names[np.concatenate(st)])


class Mesh:
    """Free loopback ports for named peers; each peer listens on its own and connects to
    all the others (explicit endpoints, multicast scouting off)."""

    def __init__(self, *names: str) -> None:
        from crowdtrack.net.session import free_ports

        self.ports = dict(zip(names, free_ports(len(names)), strict=True))

    def args(self, name: str) -> list[str]:
        """The zenoh flags of peer ``name`` for a ``crowdtrack`` service."""
        out = ["--mode", "peer", "--listen", f"tcp/127.0.0.1:{self.ports[name]}"]
        for other, port in self.ports.items():
            if other != name:
                out += ["--connect", f"tcp/127.0.0.1:{port}"]
        return out

    def config(self, name: str):
        """A ``zenoh.Config`` for peer ``name`` (the benchmark's own session)."""
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("listen/endpoints",
                          json.dumps([f"tcp/127.0.0.1:{self.ports[name]}"]))
        conf.insert_json5("connect/endpoints", json.dumps(
            [f"tcp/127.0.0.1:{p}" for n, p in self.ports.items() if n != name]))
        return conf


class Pipeline:
    """Named ``crowdtrack`` processes on a loopback mesh plus a session of our own.

    Args:
        workdir: folder for each process's log (``<name>.log``).
        stream: the stream name.
        names: the peers that will be started (each gets a port); ``"bench"`` is added
            for our own session.
        on_tracks: called with each Tracks message (in zenoh's callback thread); by
            default the messages are kept in :attr:`got` by frame (the last one of a
            frame) and the first arrival time of each frame in :attr:`arrived`.
        nice: niceness added to every child (``os.nice``), 0 for none.

    Use as a context manager: on exit every process still running is asked to stop
    (SIGTERM), waited for up to ``stop_timeout`` s (then SIGKILL), and the session closed.
    """

    def __init__(self, workdir: Path, stream: str, names: list[str], *,
                 on_tracks: Callable | None = None, nice: int = 0,
                 stop_timeout: float = 30.0) -> None:
        self.workdir, self.stream = Path(workdir), stream
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.mesh = Mesh(*names, "bench")
        self.got: dict = {}
        self.arrived: dict[int, float] = {}  # frame -> time.monotonic() of its first Tracks
        self.status: dict = {}
        self.procs: dict[str, subprocess.Popen] = {}
        self.last_tracks = 0.0  # time.monotonic() of the last Tracks message, s
        self._on_tracks = on_tracks
        self._nice, self._stop_timeout = nice, stop_timeout
        self._lock = threading.Lock()
        self._logs: list = []

    def __enter__(self) -> Pipeline:
        import zenoh

        from crowdtrack.wire.keys import status_any
        from crowdtrack.wire.messages import parse

        self._session = zenoh.open(self.mesh.config("bench"))

        def tracks(sample) -> None:
            m = parse(bytes(sample.payload))
            now = self.last_tracks = time.monotonic()
            if self._on_tracks is not None:
                self._on_tracks(m)
                return
            with self._lock:
                self.got[m.frame] = m
                self.arrived.setdefault(m.frame, now)

        def status(sample) -> None:
            m = parse(bytes(sample.payload))
            with self._lock:
                self.status[(m.service, m.ident)] = m

        self._subs = [
            self._session.declare_subscriber(f"crowdtrack/{self.stream}/tracks", tracks),
            self._session.declare_subscriber(status_any(self.stream), status),
        ]
        return self

    def start(self, name: str, args: list[str]) -> subprocess.Popen:
        """Spawn ``crowdtrack ARGS`` as peer ``name`` (log ``workdir/<name>.log``, started
        afresh, appended to on a restart of the same name)."""
        import os

        log = (self.workdir / f"{name}.log").open("a" if name in self.procs else "w")
        self._logs.append(log)
        nice = self._nice
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "crowdtrack", *args, *self.mesh.args(name)],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            preexec_fn=(lambda: os.nice(nice)) if nice else None)
        return self.procs[name]

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key`` from the benchmark's own session, to the other
        processes only (not back to its own subscribers)."""
        import zenoh

        self._session.put(key, payload, allowed_destination=zenoh.Locality.REMOTE)

    def kill(self, name: str, timeout: float = 10.0) -> None:
        """SIGKILL process ``name`` (kill -9) and reap it."""
        p = self.procs[name]
        p.send_signal(signal.SIGKILL)
        p.wait(timeout)

    def log(self, name: str) -> str:
        """Everything process ``name`` printed so far."""
        return (self.workdir / f"{name}.log").read_text(errors="replace")

    def last_frame(self) -> int:
        """The highest frame of the track stream seen so far (-1: none)."""
        with self._lock:
            return max(self.got, default=-1)

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str,
                 watch: bool = True) -> None:
        """Return once ``condition()`` holds; CrowdtrackError after ``timeout`` s, or as soon
        as a started process has exited with an error (when ``watch``)."""
        deadline = time.monotonic() + timeout
        while not condition():
            if watch:
                for n, p in self.procs.items():
                    if p.poll() not in (None, 0, -signal.SIGKILL, -signal.SIGTERM):
                        raise CrowdtrackError(f"{n} exited with {p.returncode} while waiting "
                                              f"for {what}: {self.log(n)[-600:]}")
            if time.monotonic() >= deadline:
                raise CrowdtrackError(f"timed out after {timeout:g} s waiting for {what}")
            time.sleep(0.01)

    def __exit__(self, *exc) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs.values():
            try:
                p.wait(self._stop_timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for s in self._subs:
            s.undeclare()
        self._session.close()
        for log in self._logs:
            log.close()
