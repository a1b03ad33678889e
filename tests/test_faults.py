"""Faults and hostile clients against real processes over zenoh on loopback (issue 12).

Each test reproduces defects found from outside: well-formed messages that crashed
services, forged frame numbers that ended or froze a stream, unbounded buffers, a
first frame of another size, failover with detector-born people, ``crowdtrack run``
without failover, a paused worker. The helpers (:mod:`faults`) publish anything on any
key of a running stream and kill, pause or resume a process at a given frame.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from drawn import people_frame
from faults import Faults, Live, assert_on_truth, forge

from crowdtrack.io.tables import read_tracks
from crowdtrack.wire.messages import Frame, Seeds, Tracks
from crowdtrack.wire.pipeline import Handoff, Proposals, State

SIZE = 12.0
W, H = 480, 240


def _scene(tmp: Path, truth: np.ndarray) -> tuple[Path, Path]:
    """An image folder (lossless PNG) and a seeds file for ``truth`` ``(F, N, 2)``."""
    folder = tmp / "frames"
    folder.mkdir()
    for f, pts in enumerate(truth):
        cv2.imwrite(str(folder / f"{f:04d}.png"), people_frame(pts, (H, W), size=SIZE, seed=f))
    seeds = tmp / "seeds.csv"
    rows = [f"{i},{x:.3f},{y:.3f},{SIZE},{SIZE}" for i, (x, y) in enumerate(truth[0])]
    seeds.write_text("id,x,y,w,h\n" + "\n".join(rows) + "\n")
    return folder, seeds


def _walkers(frames: int, speed: float = 1.5) -> np.ndarray:
    """``(F, 4, 2)``: people walking left and right across the 1x2 border."""
    t = np.arange(frames, dtype=float)
    rows = [(100, 80, 1), (380, 150, -1), (330, 60, 1 / 3), (300, 200, -1 / 3)]
    return np.stack([np.stack([x0 + d * speed * t, np.full(frames, float(y))], axis=1)
                     for x0, y, d in rows], axis=1)


def _on_truth(got: dict, truth: np.ndarray, frames: int) -> None:
    """Every frame arrived once, listing every person within 4 px."""
    assert sorted(got) == list(range(frames)), f"frames {sorted(got)[:5]}..{max(got)}"
    assert_on_truth(got, truth)


def _model_of(n: int) -> dict:
    """A packed KCF model of ``n`` targets like the workers' (12 px people)."""
    from crowdtrack.tracking.config import TrackerConfig
    from crowdtrack.tracking.patches import fft_size
    from crowdtrack.tracking.tracker import make_model
    from crowdtrack.wire.pipeline import pack_model

    cfg = TrackerConfig()
    m = make_model(cfg, fft_size(SIZE, cfg.appearance.padding), SIZE)
    m.init(np.random.default_rng(0).random((n, m.window, m.window, 3), dtype=np.float32))
    return pack_model(m.state())


@pytest.mark.slow
def test_hostile_well_formed_messages_crash_nothing_and_change_nothing(tmp_path):
    """Every defect of issue 12 items 1, 5-8 against a running 1x2 pipeline: crops of
    another image before frame 0, then while it runs: proposals with (K, 3) points, a
    hand-off for a tile that does not exist with a bare model, a hand-off with a model
    of other parameters, a state with (N, 7) points, tracks, proposals, births and
    crops for frame 10^9, births far ahead. Every service lives, every frame is tracked
    on its people, ingest is not released early, and every drop is counted."""
    frames = 30
    truth = _walkers(frames)
    folder, seeds = _scene(tmp_path, truth)
    tiles = ["--stream", "hostile", "--tiles", "1x2"]
    with Live(tmp_path, "hostile", "merger", "w0", "w1", "ingest") as live:
        bad = live.hostile()
        live.start("merger", ["merger", *tiles, "--out", str(tmp_path / "tracks.csv")])
        live.start("w0", ["tracker", *tiles, "--tile", "0"])
        live.start("w1", ["tracker", *tiles, "--tile", "1"])
        # 64x64 crops of frame 0 before ingest starts (they were kept, the real ones
        # dropped as duplicates, 60 % of points wrong)
        import zenoh  # noqa: F401 - the session is open: wait until the peers see us

        from crowdtrack.net.session import poll_until

        assert poll_until(lambda: len(list(live.session.liveliness().get(
            "crowdtrack/hostile/alive/tile/*/*", timeout=0.2))) >= 2, 60.0)
        for t in (0, 1):
            bad.put(f"frames/{t}", Frame.from_image(
                "hostile", 0, 0.0, np.zeros((64, 32, 3), np.uint8), width=64, height=64,
                tile=t, origin=(32 * t, 0), grid=(1, 2), margin=0))
        ingest = live.start("ingest", ["ingest", str(folder), *tiles, "--seeds", str(seeds),
                                       "--margin", "120", "--rate", "10"])
        assert live.wait_frame(3, 90.0)
        now = live.newest()  # before our own forged tracks (frame 10**9) come back to us
        # first, while ingest is surely still publishing (under load the test's session
        # may see frame 3 late): tracks that would release ingest's credit window
        bad.put("tracks", Tracks(stream="hostile", frame=10**9, ts=0.0, ids=[0], x=[1.0],
                                 y=[1.0], w=[1.0], h=[1.0], score=[1.0], state=[1]))
        p = Proposals(stream="hostile", frame=now + 1, tile=0, ts=0.0,
                      frame_published=0.0, width=W, height=H, grid=(1, 2), worker="x",
                      ids=np.array([0]), pos=np.zeros((1, 2)), score=np.ones(1))
        bad.put("proposals/0", forge(p, pos=np.zeros((1, 3))))
        bad.put("handoff/1", forge(Handoff(stream="hostile", frame=4, tile=0,
                                           ids=np.array([0])), tile=9,
                                   model={"kind": "kcf"}))
        wrong = _model_of(1)
        wrong["window"] = 64
        bad.put("handoff/0", Handoff(stream="hostile", frame=now + 1, tile=0,
                                     ids=np.array([2]), model=wrong))
        n = 4
        st = State(stream="hostile", frame=10**6, ts=0.0, arrays={
            "ids": np.arange(n), "pos": np.zeros((n, 2)), "wh": np.ones((n, 2)),
            "vel": np.zeros((n, 2)), "low": np.zeros(n, np.int64), "score": np.ones(n),
            "age": np.ones(n, np.int64), "history": np.zeros((n, 10, 2)),
            "learn": np.ones(n, bool), "edges": np.zeros((0, 2), np.int64),
            "edge_len": np.zeros(0), "ended": np.zeros(0, np.int64)})
        bad.put("state/0", forge(st, pos=np.zeros((n, 7)), frame=now, tile=0))
        bad.put("proposals/1", forge(p, frame=10**9, tile=1))
        for k in range(5):  # births far ahead (they stayed in the merger forever)
            bad.put("seeds", Seeds("hostile", 10**9 + k, [500 + k], [10.0], [10.0], [SIZE],
                                   [SIZE]))
        bad.put("frames/1", Frame.from_image(
            "hostile", 10**9, 0.0, np.zeros((H, 360, 3), np.uint8), width=W, height=H, tile=1,
            origin=(120, 0), grid=(1, 2), margin=120))
        assert ingest.wait(180) == 0, live.log("ingest")
        assert live.wait_frame(frames - 1, 60.0), live.newest()
        # our own forged tracks came back to us (without access control every subscriber
        # sees them: deploy/README.md); the rest is the merger's
        got = {f: m for f, m in live.got.items() if f != 10**9}
    logs = {n: live.log(n) for n in ("merger", "w0", "w1", "ingest")}
    codes = {n: p.returncode for n, p in live.procs.items()}
    assert all(c in (0, -15) for c in codes.values()), (codes, logs)
    _on_truth(got, truth, frames)
    assert "wrong size" in logs["w0"] and "wrong size" in logs["w1"], logs
    w = logs["w0"] + logs["w1"]
    for needle in ("no such tile", "invalid model", "expected (N, 2)", "too far ahead"):
        assert needle in w, (needle, w)
    for needle in ("expected (N, 2)", "too far ahead"):
        assert needle in logs["merger"], (needle, logs["merger"])
    assert "ahead of ingest" in logs["ingest"], logs["ingest"]


class _Run:
    """``crowdtrack run`` as a process whose output is read on a thread: the pids and
    endpoints of its services (from its first line), everything it said."""

    def __init__(self, args: list[str]) -> None:
        import threading

        self.proc = subprocess.Popen([sys.executable, "-m", "crowdtrack", "run", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        self.lines: list[str] = []
        self.pids: dict[str, int] = {}
        self.endpoints: dict[str, str] = {}
        self.stream = ""
        self._started = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            m = re.search(r"run: stream (\S+),", line)
            if m:
                self.stream = m.group(1)
                for name, pid, ep in re.findall(r"(\S+) pid (\d+) \((tcp/[\d.:]+)\)", line):
                    self.pids[name], self.endpoints[name] = int(pid), ep
                self._started.set()
        self._started.set()

    def wait_started(self, timeout: float) -> None:
        assert self._started.wait(timeout) and self.pids, self.text()

    def text(self) -> str:
        return "".join(self.lines)

    def wait(self, timeout: float) -> int:
        rc = self.proc.wait(timeout)
        self._reader.join(10)
        return rc


def _synth(tmp: Path, frames: int) -> tuple[Path, Path]:
    scene = tmp / "scene"
    r = subprocess.run([sys.executable, "-m", "crowdtrack", "synth", "concourse", "--out",
                        str(scene), "--frames", str(frames), "--size", "640x400",
                        "--target-size", "12", "--people", "120"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return next(scene.glob("video.*")), scene / "seeds.csv"


def _faulted_run(tmp_path: Path, frames: int, plan):
    """``crowdtrack run`` (2 workers, 1x2 tiles, paced at 8 frames/s so the test's session
    joins in time to act at the frame it means) on a generated scene, with the faults
    ``plan(Faults)`` adds; asserts it ends with exit 0 and every frame. Returns the
    video, seeds, run text, Tracks by frame, the tracks file and the Faults done."""
    from types import SimpleNamespace

    from faults import Watch, client_config

    video, seeds = _synth(tmp_path, frames)
    out = tmp_path / "run.csv"
    run = _Run([str(video), "--seeds", str(seeds), "--out", str(out), "--workers", "2",
                "--tiles", "1x2", "--verbose", "--rate", "8"])
    run.wait_started(60)
    with Watch(client_config([run.endpoints["merger"]]), run.stream) as watch:
        faults = plan(Faults(watch, pid_of=run.pids.__getitem__))
        faults.start()
        rc = run.wait(600)
        faults.join(10)
        got = dict(watch.got)
    text = run.text()
    (tmp_path / "run.log").write_text(text)
    assert rc == 0, text[-4000:]
    tracks = read_tracks(out)
    assert sorted(set(tracks.frame.tolist())) == list(range(frames))
    return SimpleNamespace(video=video, seeds=seeds, text=text, got=got, tracks=tracks,
                           faults=faults)


@pytest.mark.slow
def test_run_survives_a_killed_worker_with_detector_born_people_in_its_tile(tmp_path):
    """``crowdtrack run`` (2 workers, 1x2 tiles, the detector on) on a generated scene where
    people walk in; one worker is killed at frame 15: run starts a spare, the merger gives it
    the dead worker's tile — holding people the detector found — and the run ends with
    every frame and the same people (it ended with rc 1 at 31 of 80 frames, and the
    surviving worker died taking over a detector-born id)."""
    frames = 40
    r = _faulted_run(tmp_path, frames, lambda f: f.at(15, "kill", "tracker1"))
    assert "started tracker1+1" in r.text and "took over tile 1" in r.text, r.text[-3000:]
    killed_at = r.faults.done[0][2]
    assert killed_at <= 20, f"killed at frame {killed_at}: the test joined the stream late"
    assert any(i >= 1_000_000 for i in r.got[killed_at].ids), \
        "no detector-born person before the kill: the scene does not test it"
    _assert_same_people_at_the_end(tmp_path, r, frames)


def _assert_same_people_at_the_end(tmp_path, run, frames) -> None:
    """The users' people live at the last frame of ``run`` (:func:`_faulted_run`) are those
    of one undisturbed ``crowdtrack track`` (at most 5 % missing: a fault may lose
    someone at a border)."""
    ref = tmp_path / "track.csv"
    r = subprocess.run([sys.executable, "-m", "crowdtrack", "track", str(run.video),
                        "--seeds", str(run.seeds), "--out", str(ref), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ref_t = read_tracks(ref)
    tracks = run.tracks
    last = frames - 1
    mine = set(tracks.ids[(tracks.frame == last) & (tracks.state != "ended")].tolist())
    theirs = set(ref_t.ids[(ref_t.frame == last) & (ref_t.state != "ended")].tolist())
    users = {i for i in theirs if i < 1_000_000}
    assert len(users - mine) <= 0.05 * len(users), sorted(users - mine)[:10]


@pytest.mark.slow
def test_run_goes_on_when_a_worker_is_paused_and_resumed(tmp_path):
    """SIGSTOP a worker of ``crowdtrack run`` for 12 s, then SIGCONT: its tile moves to the
    other worker while it sleeps; when it wakes it must not take the tile back nor hold
    the stream (it deadlocked: rc 1 at 33 of 80 frames). The run ends with every frame."""
    import time

    # 64 frames: at 8 frames/s about 6 s of stream are left after the resume (zenoh
    # re-opens each link of the woken peer on its own backoff, up to 4 s: with 40 frames
    # the stream once ended before the link from ingest was back). This scene also has a
    # person crossing from tile 1 into tile 0 after frame 10, so the other worker waits
    # for tile 1's hand-off when tile 1 pauses: it waited for ever before session 12 (a
    # sender dying during the wait was not noticed); now it learns the model from its crop
    frames = 64
    r = _faulted_run(tmp_path, frames, lambda f: f.at(10, "pause", "tracker1")
                     .at(10, lambda: time.sleep(12.0)).at(10, "resume", "tracker1"))
    assert r.faults.done[0][2] <= 15, f"paused at frame {r.faults.done[0][2]}: joined late"
    assert "let tile 1 go" in r.text and "took over tile 1" in r.text, r.text[-4000:]
    _assert_same_people_at_the_end(tmp_path, r, frames)


def test_run_refuses_frames_below_one_before_it_starts_anything(tmp_path):
    r = subprocess.run([sys.executable, "-m", "crowdtrack", "run", "nope.mp4", "--seeds",
                        "nope.csv", "--out", str(tmp_path / "t.csv"), "--frames", "-1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "--frames -1: need at least one frame" in r.stderr
    assert "pid" not in r.stdout  # no service was started


def test_too_many_seeds_are_refused_up_front_not_after_minutes(tmp_path):
    """100,000 seeds grew ``track`` to 21 GB and died in a MemoryError after 4 minutes:
    more than ``[pipeline] max_targets`` are refused at once, naming the limit."""
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "0000.png"), np.zeros((H, W, 3), np.uint8))
    rng = np.random.default_rng(0)
    n = 20_001
    xy = rng.uniform(0, [W - 1, H - 1], (n, 2))
    seeds = tmp_path / "seeds.csv"
    seeds.write_text("id,x,y,w,h\n" + "".join(f"{i},{x:.1f},{y:.1f},12,12\n"
                                              for i, (x, y) in enumerate(xy)))
    for cmd in ("track", "run"):
        r = subprocess.run([sys.executable, "-m", "crowdtrack", cmd, str(folder), "--seeds",
                            str(seeds), "--out", str(tmp_path / "t.csv")],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (cmd, r.stderr[-2000:])
        assert "20001 seeds" in r.stderr and "max_targets" in r.stderr, r.stderr


@pytest.mark.slow
def test_a_crowdtrack_folder_in_the_working_directory_does_not_break_run(tmp_path):
    """Run from the checkout's parent, ``python -m crowdtrack`` found the checkout's
    ``crowdtrack`` folder first and every service died of an ImportError."""
    frames = 8
    folder, seeds = _scene(tmp_path, _walkers(frames))
    (tmp_path / "crowdtrack" / "shared").mkdir(parents=True)
    # -P for run itself, as the crowdtrack console script: its services are the question
    r = subprocess.run([sys.executable, "-P", "-m", "crowdtrack", "run", str(folder), "--seeds",
                        str(seeds), "--out", str(tmp_path / "t.csv")], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert sorted(set(read_tracks(tmp_path / "t.csv").frame.tolist())) == list(range(frames))
