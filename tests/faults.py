"""Test helpers for faults and hostile clients against real processes over zenoh.

- :class:`Live`: ``crowdtrack`` services as real processes on a loopback mesh (explicit
  endpoints, scouting off), with the test's own session collecting every Tracks message.
- :class:`Hostile`: a client of a running stream that publishes anything on any key —
  raw bytes, or a well-formed message with any field replaced (:func:`forge`).
- :class:`Faults`: kill, pause (SIGSTOP) or resume (SIGCONT) a process when the track
  stream reaches a given frame, on a thread that watches the stream.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from crowdtrack.bench.procs import Mesh, forge

__all__ = ["Faults", "Hostile", "Live", "Watch", "assert_on_truth", "client_config", "forge",
           "spawn"]


def spawn(args: list[str], log: Path) -> subprocess.Popen:
    """``crowdtrack args`` as a process, its output in ``log``."""
    return subprocess.Popen([sys.executable, "-P", "-m", "crowdtrack", *args],
                            stdout=log.open("w"), stderr=subprocess.STDOUT)


class Watch:
    """A session of the test's own on ``config`` (a ``zenoh.Config``) that collects every
    Tracks message of ``stream`` by frame (:attr:`got`); a context manager."""

    def __init__(self, config, stream: str) -> None:
        self.config, self.stream = config, stream
        self.got: dict = {}
        self._changed = threading.Condition()

    def __enter__(self) -> Watch:
        import zenoh

        from crowdtrack.wire.messages import parse

        self.session = zenoh.open(self.config)

        def on_tracks(sample) -> None:
            m = parse(bytes(sample.payload))
            with self._changed:
                self.got[m.frame] = m
                self._changed.notify_all()

        self._sub = self.session.declare_subscriber(f"crowdtrack/{self.stream}/tracks",
                                                    on_tracks)
        return self

    def newest(self) -> int:
        """The newest frame whose tracks arrived (-1: none)."""
        with self._changed:
            return max(self.got, default=-1)

    def wait_frame(self, frame: int, timeout: float) -> bool:
        """Block until tracks of ``frame`` or later arrived (False after ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while max(self.got, default=-1) < frame:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
        return True

    def hostile(self) -> Hostile:
        """A hostile client on this session."""
        return Hostile(self.session, self.stream)

    def __exit__(self, *exc) -> None:
        self._sub.undeclare()
        self.session.close()


def assert_on_truth(got: dict, truth) -> None:
    """Every Tracks message in ``got`` (frame -> message) lists every person of ``truth``
    ``(F, N, 2)`` (ids 0..N-1, ended rows aside), each within 4 px of its point."""
    import numpy as np

    ids = list(range(truth.shape[1]))
    for f, msg in got.items():
        live = msg.state != 3
        assert sorted(msg.ids[live].tolist()) == ids, f"frame {f}: {msg.ids}"
        for i, x, y in zip(msg.ids, msg.x, msg.y, strict=True):
            assert np.hypot(x - truth[f, i, 0], y - truth[f, i, 1]) < 4.0, f"frame {f}: {i}"


def client_config(connect: list[str]):
    """A ``zenoh.Config`` for a peer that connects to ``connect`` (scouting off)."""
    import json

    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    # the process it joins may not listen yet: retry every 0.1 s, not zenoh's 1-4 s
    conf.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 200,
                                                    "period_increase_factor": 1.0}))
    return conf


class Live(Watch):
    """A pipeline of real processes on a loopback mesh, with the test's own session
    collecting every Tracks message by frame (:attr:`got`). ``start(name, args)`` spawns
    ``crowdtrack args`` as peer ``name`` (log in ``tmp/<name>.log``); on exit every process
    is stopped and waited for."""

    def __init__(self, tmp: Path, stream: str, *names: str) -> None:
        self.tmp = tmp
        self.mesh = Mesh(*names, "test")
        self.procs: dict[str, subprocess.Popen] = {}
        super().__init__(self.mesh.config("test"), stream)

    def start(self, name: str, args: list[str]) -> subprocess.Popen:
        self.procs[name] = spawn([*args, *self.mesh.args(name)], self.tmp / f"{name}.log")
        return self.procs[name]

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def __exit__(self, *exc) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)  # a paused one must see its SIGTERM
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
        super().__exit__(*exc)


class Hostile:
    """Publishes anything on any key of ``stream``: ``put("proposals/0", payload)`` puts
    on ``crowdtrack/<stream>/proposals/0``; counts what it sent."""

    def __init__(self, session, stream: str) -> None:
        self.session, self.stream = session, stream
        self.sent = 0

    def key(self, tail: str) -> str:
        return f"crowdtrack/{self.stream}/{tail}"

    def put(self, tail: str, payload) -> None:
        """Publish ``payload`` (bytes, or a message: encoded) on the stream's ``tail`` key."""
        import zenoh

        data = payload if isinstance(payload, bytes | bytearray) else payload.encode()
        # BLOCK, as the services' own publishers: zenoh's default for a put is to drop
        # when a link's queue is full (crops fill them), and a lost forged message
        # would make a test fail at random
        self.session.put(self.key(tail), bytes(data),
                         congestion_control=zenoh.CongestionControl.BLOCK)
        self.sent += 1


class Faults:
    """Do something to a process when the track stream ``live`` watches (a :class:`Watch`;
    a :class:`Live`'s processes by name, or ``pid_of(name)``) reaches a frame:
    ``at(frame, "kill" | "pause" | "resume" | callable, name)``. Actions run in the
    order given, each once its frame has arrived, on one thread; :attr:`done` lists
    ``(action, name, frame seen)`` as they happen; :meth:`join` waits for them all."""

    def __init__(self, live: Watch, timeout: float = 180.0, pid_of=None) -> None:
        self.live, self.timeout = live, timeout
        # which process a name is: a Live's own, or pids read from crowdtrack run's output
        self.pid_of = pid_of or (lambda name: live.procs[name].pid)
        self.plan: list[tuple[int, object, str]] = []
        self.done: list[tuple[str, str, int]] = []
        self.error: str | None = None
        self._thread: threading.Thread | None = None

    def at(self, frame: int, action, name: str = "") -> Faults:
        self.plan.append((frame, action, name))
        return self

    def start(self) -> Faults:
        self._thread = threading.Thread(target=self._run, name="faults", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        for frame, action, name in self.plan:
            if not self.live.wait_frame(frame, self.timeout):
                self.error = f"the stream never reached frame {frame} (newest {self.live.newest()})"
                return
            seen = self.live.newest()
            if callable(action):
                action()
                label = getattr(action, "__name__", "call")
            else:
                sig = {"kill": signal.SIGKILL, "pause": signal.SIGSTOP,
                       "resume": signal.SIGCONT}[action]
                os.kill(self.pid_of(name), sig)
                label = action
            self.done.append((label, name, seen))

    def join(self, timeout: float = 300.0) -> None:
        """Wait for every action; AssertionError if one could not be done."""
        if self._thread is not None:
            self._thread.join(timeout)
        assert self.error is None, self.error
        assert len(self.done) == len(self.plan), f"done {self.done} of {self.plan}"
