"""The distributed pipeline end to end: real processes, real zenoh on loopback.

``crowdtrack run`` against ``crowdtrack track`` on a generated scene; a target
walking across a tile border and two targets meeting at one, on frames drawn
here; garbage and wrong-version messages injected into a running pipeline.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cv2
import msgpack
import numpy as np
import pytest
from drawn import people_frame
from faults import Live, assert_on_truth

from crowdtrack.bench.procs import Mesh
from crowdtrack.io.tables import read_tracks

SIZE = 12.0
W, H = 480, 240


def _cli(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "crowdtrack", *args], capture_output=True,
                          text=True, timeout=timeout)


def _points(tracks, frame):
    m = tracks.frame == frame
    return dict(zip(tracks.ids[m].tolist(), tracks.xy[m], strict=True))


def _assert_same(a_path: Path, b_path: Path, frames: int | None = None) -> None:
    """Same ids in every frame (of the first ``frames``), every point within 0.5 px."""
    a, b = read_tracks(a_path), read_tracks(b_path)
    fa = sorted(g for g in set(a.frame.tolist()) if frames is None or g < frames)
    assert fa == sorted(set(b.frame.tolist()))
    for f in fa:
        pa, pb = _points(a, f), _points(b, f)
        assert set(pa) == set(pb), f"frame {f}: ids differ"
        d = np.array([np.linalg.norm(pa[i] - pb[i]) for i in pa])
        assert np.all(d <= 0.5), f"frame {f}: {np.sum(d > 0.5)} points > 0.5 px apart"


def _draw(points, seed):
    return people_frame(points, (H, W), size=SIZE, seed=seed)


def _scene(tmp: Path, truth: np.ndarray) -> tuple[Path, Path]:
    """An image folder (lossless PNG) and a seeds file for ``truth`` ``(F, N, 2)``."""
    folder = tmp / "frames"
    folder.mkdir()
    for f, pts in enumerate(truth):
        cv2.imwrite(str(folder / f"{f:04d}.png"), _draw(pts, f))
    seeds = tmp / "seeds.csv"
    rows = [f"{i},{x:.3f},{y:.3f},{SIZE},{SIZE}" for i, (x, y) in enumerate(truth[0])]
    seeds.write_text("id,x,y,w,h\n" + "\n".join(rows) + "\n")
    return folder, seeds


@pytest.mark.slow
def test_run_equals_track_on_a_generated_scene(tmp_path):
    scene = tmp_path / "scene"
    r = _cli("synth", "concourse", "--out", str(scene), "--frames", "40", "--size", "640x400",
             "--target-size", "12", "--people", "120")
    assert r.returncode == 0, r.stderr
    video = next(scene.glob("video.*"))
    ref, out = tmp_path / "track.csv", tmp_path / "run.csv"
    r = _cli("track", str(video), "--seeds", str(scene / "seeds.csv"), "--out", str(ref),
             "--quiet")
    assert r.returncode == 0, r.stderr
    r = _cli("run", str(video), "--seeds", str(scene / "seeds.csv"), "--out", str(out),
             "--workers", "2", "--tiles", "2x2")
    assert r.returncode == 0, r.stderr + r.stdout
    assert "frames/s" in r.stdout
    # progress, not on a terminal: plain lines, the last one with every frame
    assert re.search(r"^run: (\d+)/\1 frames, [\d.]+ frames/s$", r.stderr, re.M), r.stderr
    _assert_same(ref, out)
    # tiles cut where each holds about as many people: the same tracks again
    balanced = tmp_path / "balanced.csv"
    r = _cli("run", str(video), "--seeds", str(scene / "seeds.csv"), "--out", str(balanced),
             "--workers", "2", "--tiles", "2x2", "--balance", "--frames", "20")
    assert r.returncode == 0, r.stderr + r.stdout
    assert "2x2@x=" in r.stdout and "@y=" in r.stdout, r.stdout
    _assert_same(ref, balanced, frames=20)
    # workers of one thread that respond ahead of the state: the same file, byte for byte
    config = tmp_path / "ahead.toml"
    config.write_text("[compute]\nthreads = 1\n[pipeline]\nrespond_ahead = true\n")
    ahead = tmp_path / "ahead.csv"
    r = _cli("run", str(video), "--seeds", str(scene / "seeds.csv"), "--out", str(ahead),
             "--workers", "2", "--tiles", "2x2", "--config", str(config), "--verbose")
    assert r.returncode == 0, r.stderr + r.stdout
    assert ahead.read_bytes() == out.read_bytes()
    counts = [tuple(map(int, m)) for m in re.findall(
        r"(\d+) responded ahead of the state \((\d+) taken\)", r.stdout + r.stderr)]
    assert counts and sum(c[0] for c in counts) > 0, r.stdout + r.stderr
    assert sum(c[1] for c in counts) > 0.5 * sum(c[0] for c in counts), counts
    # people walked in: the detector (on by default) found them in the tiles as in one
    # process, tentative first
    t = read_tracks(out)
    born = t.ids >= 1_000_000
    assert born.any() and "tentative" in set(t.state[born].tolist())


@pytest.mark.slow
def test_border_crossing_keeps_id_and_meeting_targets_stay_apart(tmp_path):
    """1x2 tiles split the image at x = 240. Target 0 walks across the border; targets 1
    and 2 walk towards each other and meet at the border (one size apart), then part."""
    frames = 28
    t = np.arange(frames, dtype=float)
    walker = np.stack([200 + 3.0 * t, np.full(frames, 60.0)], axis=1)
    a = np.stack([210 + 1.5 * np.minimum(t, 14) - 1.5 * np.maximum(t - 14, 0),
                  np.full(frames, 160.0)], axis=1)
    b = np.stack([270 - 1.5 * np.minimum(t, 14) + 1.5 * np.maximum(t - 14, 0),
                  np.full(frames, 160.0)], axis=1)
    truth = np.stack([walker, a, b], axis=1)  # (F, 3, 2); a and b are 9 px apart at t = 14
    folder, seeds = _scene(tmp_path, truth)
    out, ref = tmp_path / "run.csv", tmp_path / "track.csv"
    r = _cli("run", str(folder), "--seeds", str(seeds), "--out", str(out), "--workers", "2",
             "--tiles", "1x2")
    assert r.returncode == 0, r.stderr + r.stdout
    tracks = read_tracks(out)
    for f in range(frames):
        p = _points(tracks, f)
        assert sorted(p) == [0, 1, 2], f"frame {f}: ids {sorted(p)}"
        for i in range(3):
            assert np.linalg.norm(p[i] - truth[f, i]) < 3.0, f"frame {f}: target {i} off"
        assert np.linalg.norm(p[1] - p[2]) > 0.5 * SIZE, f"frame {f}: 1 and 2 merged"
    xs = [_points(tracks, f)[0][0] for f in range(frames)]
    assert xs[0] < 240 < xs[-1]  # it did cross
    assert np.max(np.abs(np.diff(xs) - 3.0)) < 2.0  # and never jumped
    r = _cli("track", str(folder), "--seeds", str(seeds), "--out", str(ref), "--quiet")
    assert r.returncode == 0, r.stderr
    _assert_same(ref, out)


def _spawn(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "crowdtrack", *args],
                            stdout=log.open("w"), stderr=subprocess.STDOUT)


class _Mesh(Mesh):
    """The benchmarks' loopback mesh (:class:`crowdtrack.bench.procs.Mesh`) plus a session
    for the test's own peer."""

    def session(self, name: str):
        """An open zenoh session for the peer ``name`` (a context manager)."""
        import zenoh

        return zenoh.open(self.config(name))


@pytest.mark.slow
def test_bad_messages_are_counted_and_dropped_while_the_pipeline_goes_on(tmp_path):
    from crowdtrack.net.session import poll_until

    frames = 16
    t = np.arange(frames, dtype=float)
    truth = np.stack([np.stack([100 + 2.0 * t, np.full(frames, 80.0)], axis=1),
                      np.stack([380 - 2.0 * t, np.full(frames, 150.0)], axis=1)], axis=1)
    folder, seeds = _scene(tmp_path, truth)
    mesh = _Mesh("merger", "tracker", "ingest", "test")
    zargs = mesh.args
    stream = "garbage"
    out = tmp_path / "tracks.csv"
    procs = {}
    with mesh.session("test") as session:
        seen = []
        sub = session.declare_subscriber(f"crowdtrack/{stream}/tracks",
                                         lambda s: seen.append(bytes(s.payload)))
        procs["merger"] = _spawn(["merger", "--stream", stream, "--tiles", "1x2", "--out",
                                  str(out), *zargs("merger")], tmp_path / "merger.log")
        procs["tracker"] = _spawn(["tracker", "--stream", stream, "--tiles", "1x2", "--tile",
                                   "0", "--tile", "1", *zargs("tracker")],
                                  tmp_path / "tracker.log")
        try:
            assert poll_until(lambda: len(list(session.liveliness().get(
                f"crowdtrack/{stream}/alive/merger/*", timeout=0.2))) > 0, 60.0)
            bad = [b"\xff\x00garbage", msgpack.packb({"v": 7, "kind": "proposals"}),
                   msgpack.packb({"v": 1, "kind": "proposals", "stream": stream})]
            for key in (f"crowdtrack/{stream}/proposals/0", f"crowdtrack/{stream}/state",
                        f"crowdtrack/{stream}/handoff/1", f"crowdtrack/{stream}/seeds"):
                for payload in bad:
                    session.put(key, payload)
            procs["ingest"] = _spawn(["ingest", str(folder), "--stream", stream, "--seeds",
                                      str(seeds), "--tiles", "1x2", "--margin", "120",
                                      *zargs("ingest")], tmp_path / "ingest.log")
            for payload in bad:  # and while it runs
                session.put(f"crowdtrack/{stream}/proposals/1", payload)
                session.put(f"crowdtrack/{stream}/state", payload)
            # a frame of the wrong size, ahead of the real one (the window holds ingest back)
            assert poll_until(lambda: len(seen) >= 3, 60.0)
            from crowdtrack.wire.messages import Frame

            session.put(f"crowdtrack/{stream}/frames/0", Frame.from_image(
                stream, 12, 0.48, np.zeros((10, 10, 3), np.uint8), width=W, height=H, tile=0,
                grid=(1, 2), margin=120).encode())
            assert procs["ingest"].wait(120) == 0, (tmp_path / "ingest.log").read_text()
        finally:
            for p in procs.values():
                if p.poll() is None:
                    p.terminate()
            codes = {n: p.wait(30) for n, p in procs.items()}
            sub.undeclare()
    logs = {n: (tmp_path / f"{n}.log").read_text() for n in procs}
    assert codes["merger"] == 0 and codes["tracker"] == 0, logs
    assert "unknown schema version" in logs["merger"] and "dropped" in logs["merger"], logs
    assert "unknown schema version" in logs["tracker"], logs
    assert "wrong size" in logs["tracker"], logs
    tracks = read_tracks(out)
    assert sorted(set(tracks.frame.tolist())) == list(range(frames))
    for f in range(frames):
        p = _points(tracks, f)
        assert sorted(p) == [0, 1]
        assert all(np.linalg.norm(p[i] - truth[f, i]) < 3.0 for i in (0, 1))
    assert len(seen) >= frames


@pytest.mark.slow
def test_ctrl_c_stops_run_and_every_process_it_started(tmp_path):
    import os
    import re
    import signal
    import time

    # long enough that no machine finishes it in the half second before Ctrl-C (200 frames
    # did, once the tracker got faster): someone pacing up and down, 200 frames drawn, the
    # same 200 again five times over (the path is periodic)
    t = np.arange(200.0)
    truth = np.stack([np.stack([100 + 30 * np.sin(2 * np.pi * t / 200), np.full(t.size, 80.0)],
                               axis=1)], axis=1)
    folder, seeds = _scene(tmp_path, truth)
    for f in range(200, 1200):
        (folder / f"{f:04d}.png").write_bytes((folder / f"{f % 200:04d}.png").read_bytes())
    cmd = [sys.executable, "-m", "crowdtrack", "run", str(folder), "--seeds", str(seeds),
           "--out", str(tmp_path / "t.csv"), "--workers", "2", "--tiles", "1x2"]
    # the run starts with SIGINT at its default, unblocked, as under a terminal: a child
    # inherits an ignored or blocked SIGINT from the test process (whatever ran in it
    # before), and Python then never raises KeyboardInterrupt. exec keeps the pid.
    reset = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
             "signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT]); "
             "os.execv(sys.argv[1], sys.argv[1:])")
    proc = subprocess.Popen([sys.executable, "-c", reset, *cmd], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()  # "run: stream ..., merger pid N, tracker0 pid N, ..."
    pids = [int(p) for p in re.findall(r"pid (\d+)", line)]
    assert len(pids) == 4, line
    time.sleep(0.5)  # let the pipeline get going (not waiting for discovery: it is running)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.slow
def test_services_report_status_and_crowdtrack_status_shows_them(tmp_path):
    zargs = _Mesh("merger", "tracker", "status").args

    procs = [_spawn(["merger", "--stream", "health", "--tiles", "1x2", *zargs("merger")],
                    tmp_path / "merger.log"),
             _spawn(["tracker", "--stream", "health", "--tiles", "1x2", "--tile", "0",
                     "--tile", "1", *zargs("tracker")], tmp_path / "tracker.log")]
    try:
        r = _cli("status", "health", "--once", "--wait", "4", *zargs("status"), timeout=60)
    finally:
        for p in procs:
            p.terminate()
        codes = [p.wait(30) for p in procs]
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    merger = [ln for ln in lines if ln.startswith("merger")]
    tracker = [ln for ln in lines if ln.startswith("tracker")]
    assert merger and tracker, r.stdout
    assert "frames_out" in merger[0] and "dropped" in merger[0]
    assert "last_solve_ms" in tracker[0]
    assert any(s in tracker[0] for s in ("waiting", "running")), tracker[0]
    assert codes == [0, 0]


def test_status_table_marks_silent_services_stale():
    from crowdtrack.client.status import format_status
    from crowdtrack.wire.status import Status

    now = 1000.0
    fresh = Status(stream="s", service="tracker", ident="abcdef123", state="running", frame=7,
                   uptime=12.0, counters={"frames_in": 7, "targets": {"0": 40, "1": 38}},
                   published=now - 0.5)
    old = Status(stream="s", service="merger", ident="99", state="running", frame=3,
                 uptime=30.0, counters={"frames_out": 3}, published=now - 60)
    table = format_status({("tracker", "abcdef123"): fresh, ("merger", "99"): old}, now=now)
    rows = table.splitlines()[2:]
    assert rows[0].startswith("tracker") and "running" in rows[0] and "0:40 1:38" in rows[0]
    assert rows[1].startswith("merger") and "stale" in rows[1]


@pytest.mark.slow
def test_births_from_a_file_run_equals_track(tmp_path):
    """Two people walk in at frame 6 (one on each side of the border): born from seeds
    messages in the pipeline, from the births file in one process — the same tracks."""
    frames = 16
    t = np.arange(frames, dtype=float)
    truth = np.stack([np.stack([60 + 2.0 * t, np.full(frames, 60.0)], axis=1),
                      np.stack([420 - 2.0 * t, np.full(frames, 180.0)], axis=1),
                      np.stack([150 + 1.5 * t, np.full(frames, 120.0)], axis=1),
                      np.stack([300 - 1.5 * t, np.full(frames, 200.0)], axis=1)], axis=1)
    folder = tmp_path / "frames"
    folder.mkdir()
    for f in range(frames):
        pts = truth[f] if f >= 6 else truth[f, :2]
        cv2.imwrite(str(folder / f"{f:04d}.png"), _draw(pts, f))
    seeds = tmp_path / "seeds.csv"
    seeds.write_text("id,x,y,w,h\n" + "".join(f"{i},{x},{y},{SIZE},{SIZE}\n"
                                             for i, (x, y) in enumerate(truth[0, :2])))
    births = tmp_path / "births.csv"
    births.write_text("frame,id,x,y,w,h\n" + "".join(
        f"6,{i},{truth[6, i, 0]},{truth[6, i, 1]},{SIZE},{SIZE}\n" for i in (2, 3)))
    ref, out = tmp_path / "track.csv", tmp_path / "run.csv"
    r = _cli("track", str(folder), "--seeds", str(seeds), "--births", str(births), "--out",
             str(ref), "--quiet")
    assert r.returncode == 0, r.stderr
    r = _cli("run", str(folder), "--seeds", str(seeds), "--births", str(births), "--out",
             str(out), "--workers", "2", "--tiles", "1x2")
    assert r.returncode == 0, r.stderr + r.stdout
    _assert_same(ref, out)
    tracks = read_tracks(out)
    assert sorted(_points(tracks, 6)) == [0, 1, 2, 3] and sorted(_points(tracks, 5)) == [0, 1]
    for i in (2, 3):
        assert np.linalg.norm(_points(tracks, frames - 1)[i] - truth[-1, i]) < 3.0


def _walkers(frames: int, speed: float, n: int) -> np.ndarray:
    """``(F, n, 2)``: people walking left and right across the 1x2 border at ``speed``."""
    t = np.arange(frames, dtype=float)
    rows = [(100, 80, 1), (380, 150, -1), (330, 60, 1 / 3), (300, 200, -1 / 3)][:n]
    return np.stack([np.stack([x0 + d * speed * t, np.full(frames, float(y))], axis=1)
                     for x0, y, d in rows], axis=1)


@pytest.mark.slow
def test_merger_killed_and_restarted_resumes_from_its_checkpoint(tmp_path):
    """kill -9 the merger mid-stream and start it again with the same checkpoint file: the
    stream carries on where it stopped, every id kept — the same tracks as one process."""
    from crowdtrack.net.session import poll_until

    frames = 40
    truth = _walkers(frames, 2.0, 3)
    folder, seeds = _scene(tmp_path, truth)
    tiles = ["--stream", "restart", "--tiles", "1x2"]
    merger = ["merger", *tiles, "--checkpoint", str(tmp_path / "merger.ckpt")]
    with Live(tmp_path, "restart", "merger", "tracker", "ingest") as live:
        live.start("merger", merger)
        live.start("tracker", ["tracker", *tiles, "--tile", "0", "--tile", "1"])
        ingest = live.start("ingest", ["ingest", str(folder), *tiles, "--seeds", str(seeds),
                                       "--margin", "120"])
        assert poll_until(lambda: max(live.got, default=-1) >= 10, 90.0)
        live.procs["merger"].kill()  # kill -9
        live.procs["merger"].wait(10)
        live.start("merger", merger)  # the same command, the same checkpoint file
        assert ingest.wait(120) == 0, live.log("ingest")
    assert "resuming from" in live.log("merger")
    assert sorted(live.got) == list(range(frames))
    ref = tmp_path / "track.csv"
    r = _cli("track", str(folder), "--seeds", str(seeds), "--out", str(ref), "--quiet")
    assert r.returncode == 0, r.stderr
    want = read_tracks(ref)
    for f, msg in live.got.items():
        p = _points(want, f)
        alive = msg.state != 3
        assert sorted(p) == sorted(msg.ids[alive].tolist()), f"frame {f}"
        for i, x, y in zip(msg.ids[alive], msg.x[alive], msg.y[alive], strict=True):
            assert np.hypot(*(p[int(i)] - (x, y))) <= 0.5, f"frame {f} id {i}"


@pytest.mark.slow
def test_births_put_while_the_merger_is_down_are_not_lost(tmp_path):
    """People appear one a frame (a births file, published by ingest as seeds messages);
    the merger is killed and restarted mid-way: the births it had not merged — held in
    the dead merger's inbox or put while none ran — come again from ingest (its seeds
    queryable answers ``?after=F``), and every one of them is tracked."""
    from crowdtrack.net.session import poll_until

    frames, first, n_born = 36, 6, 14
    t = np.arange(frames, dtype=float)
    walk = _walkers(frames, 1.5, 2)
    born_at = {2 + k: first + k for k in range(n_born)}  # person -> the frame it appears
    xs = 60.0 + 26.0 * np.arange(n_born)
    still = np.stack([np.stack([np.full(frames, x), np.full(frames, 40.0 + 10 * (k % 3))
                                + 0.5 * t], axis=1) for k, x in enumerate(xs)], axis=1)
    truth = np.concatenate([walk, still], axis=1)
    folder = tmp_path / "frames"
    folder.mkdir()
    for f in range(frames):
        shown = [i for i in range(truth.shape[1]) if born_at.get(i, 0) <= f]
        cv2.imwrite(str(folder / f"{f:04d}.png"), _draw(truth[f, shown], f))
    seeds = tmp_path / "seeds.csv"
    seeds.write_text("id,x,y,w,h\n" + "".join(f"{i},{x},{y},{SIZE},{SIZE}\n"
                                             for i, (x, y) in enumerate(truth[0, :2])))
    births = tmp_path / "births.csv"
    births.write_text("frame,id,x,y,w,h\n" + "".join(
        f"{g},{i},{truth[g, i, 0]},{truth[g, i, 1]},{SIZE},{SIZE}\n"
        for i, g in born_at.items()))
    tiles = ["--stream", "rebirth", "--tiles", "1x2"]
    merger = ["merger", *tiles, "--checkpoint", str(tmp_path / "merger.ckpt")]
    with Live(tmp_path, "rebirth", "merger", "tracker", "ingest") as live:
        live.start("merger", merger)
        live.start("tracker", ["tracker", *tiles, "--tile", "0", "--tile", "1"])
        ingest = live.start("ingest", ["ingest", str(folder), *tiles, "--seeds", str(seeds),
                                       "--births", str(births), "--margin", "120"])
        assert poll_until(lambda: max(live.got, default=-1) >= 10, 90.0)
        live.procs["merger"].kill()  # kill -9: the births of frames after its last are gone
        live.procs["merger"].wait(10)
        live.start("merger", merger)
        assert ingest.wait(120) == 0, live.log("ingest")
    assert "resuming from" in live.log("merger")
    assert sorted(live.got) == list(range(frames))
    last = live.got[frames - 1]
    alive = set(last.ids[last.state != 3].tolist())
    assert set(born_at) <= alive, f"births lost: {sorted(set(born_at) - alive)}"
    for i, g in born_at.items():  # each from the frame it was seen in
        assert i in live.got[g].ids and i not in live.got[g - 1].ids


@pytest.mark.slow
def test_worker_killed_its_tiles_move_to_the_other_and_ids_are_kept(tmp_path):
    """Two workers on 1x2 tiles; kill -9 the one serving tile 1 mid-stream: the merger
    gives tile 1 to the other worker with its last checkpoint, within a few frames; every
    target keeps its id and stays on its person."""
    import re

    from crowdtrack.net.session import poll_until

    frames = 50
    truth = _walkers(frames, 1.5, 4)
    folder, seeds = _scene(tmp_path, truth)
    tiles = ["--stream", "failover", "--tiles", "1x2"]
    with Live(tmp_path, "failover", "merger", "w0", "w1", "ingest") as live:
        live.start("merger", ["merger", *tiles])
        live.start("w0", ["tracker", *tiles, "--tile", "0"])
        live.start("w1", ["tracker", *tiles, "--tile", "1"])
        ingest = live.start("ingest", ["ingest", str(folder), *tiles, "--seeds", str(seeds),
                                       "--margin", "120"])
        assert poll_until(lambda: max(live.got, default=-1) >= 15, 90.0)
        live.procs["w1"].kill()  # kill -9 the worker of tile 1
        assert ingest.wait(120) == 0, live.log("ingest")
    merger, w0 = live.log("merger"), live.log("w0")
    assert "assigned to" in merger and "took over tile 1" in w0, (merger, w0)
    took = int(re.search(r"frame (\d+): took over tile 1", w0).group(1))
    killed = int(re.search(r"assigned to \S+ after frame (\d+)", merger).group(1))
    assert took - killed <= 8  # within the credit window and a frame or two
    assert sorted(live.got) == list(range(frames))
    assert_on_truth(live.got, truth)  # on their people throughout (coasting while unserved)


def _assert_equals_track(got: dict, folder: Path, seeds: Path, tmp: Path) -> float:
    """Every Tracks message in ``got`` lists the ids of ``crowdtrack track``'s frame, each
    within 0.5 px of its point there; returns the largest difference, px."""
    ref = tmp / "track.csv"
    r = _cli("track", str(folder), "--seeds", str(seeds), "--out", str(ref), "--quiet")
    assert r.returncode == 0, r.stderr
    want = read_tracks(ref)
    worst = 0.0
    for f, msg in got.items():
        p = _points(want, f)
        alive = msg.state != 3
        assert sorted(p) == sorted(msg.ids[alive].tolist()), f"frame {f}"
        for i, x, y in zip(msg.ids[alive], msg.x[alive], msg.y[alive], strict=True):
            d = float(np.hypot(*(p[int(i)] - (x, y))))
            assert d <= 0.5, f"frame {f} id {i}: {d:.3f} px"
            worst = max(worst, d)
    return worst


@pytest.mark.slow
def test_a_worker_added_mid_stream_takes_a_tile_and_the_tracks_equal_one_process(tmp_path):
    """One worker serves both tiles of 1x2; a second one, started mid-stream without a tile,
    gets tile 1: the first worker answers it up to the hand-over frame and checkpoints it,
    the new one adopts it from the merger's state and that checkpoint and answers from
    there. Within 10 frames of the decision; every frame, every id; the same tracks as one
    uninterrupted process."""
    import re

    from crowdtrack.net.session import poll_until

    frames = 120
    truth = _walkers(frames, 1.0, 4)
    folder, seeds = _scene(tmp_path, truth)
    tiles = ["--stream", "rebalance", "--tiles", "1x2"]
    with Live(tmp_path, "rebalance", "merger", "w0", "w1", "ingest") as live:
        live.start("merger", ["merger", *tiles])
        live.start("w0", ["tracker", *tiles, "--tile", "0", "--tile", "1"])
        # paced (offline: nothing dropped) so that the stream outlasts a process start
        ingest = live.start("ingest", ["ingest", str(folder), *tiles, "--seeds", str(seeds),
                                       "--margin", "120", "--rate", "10"])
        assert poll_until(lambda: max(live.got, default=-1) >= 3, 90.0)
        live.start("w1", ["tracker", *tiles])  # a spare
        assert ingest.wait(180) == 0, live.log("ingest")
    merger, w0, w1 = live.log("merger"), live.log("w0"), live.log("w1")
    decided = re.search(r"rebalancing after frame (\d+): tile (\d+)", merger)
    assert decided, merger
    tile = int(decided.group(2))
    took = re.search(rf"frame (\d+): took over tile {tile} from worker \S+ \((\d+) targets, "
                     r"(\d+) models from the hand-over checkpoint", w1)
    assert took, (merger, w0, w1)
    released = re.search(rf"after frame (\d+): tile {tile} handed to worker", w0)
    assert released, w0
    first = int(took.group(1))
    assert int(released.group(1)) == first - 1  # one owner per frame
    assert int(took.group(2)) == int(took.group(3))  # every model from the checkpoint
    assert first - int(decided.group(1)) <= 10, (merger, w1)
    assert f"tile {tile} moved to worker" in merger, merger
    assert "not the tile's worker" not in merger and " 0 target answers missing" in merger
    assert sorted(live.got) == list(range(frames))
    assert first < frames - 5  # mid-stream
    worst = _assert_equals_track(live.got, folder, seeds, tmp_path)
    print(f"hand-over at frame {first} (decided after {decided.group(1)}), worst {worst} px")
