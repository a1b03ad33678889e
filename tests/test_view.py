"""``crowdtrack view`` in a real browser: headless Chromium (Debian's package) loads the
page against a live pipeline on loopback; the canvas has pixels drawn where the tracks
are, the counts update, and the page carries on after the merger is killed and
restarted. Also the page's binary messages, byte for byte."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest
from faults import Live

from crowdtrack.bench.browser import Browser, chromium
from crowdtrack.client.view import tracks_packet
from crowdtrack.net.session import free_port, poll_until
from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.wire.messages import Tracks


def test_the_tracks_message_is_a_header_and_typed_arrays():
    msg = Tracks(stream="s", frame=7, ts=0.28, ids=np.array([3, 1_000_001]),
                 x=np.array([10.5, 20.0]), y=np.array([5.0, 6.25]), w=np.ones(2),
                 h=np.ones(2), score=np.ones(2), state=np.array([1, 0]), published=123.5)
    b = tracks_packet(msg, 640, 480)
    assert len(b) == 40 + 2 * (8 + 4 + 4 + 1)
    kind, version, _, frame, ts, published, n, w, h = struct.unpack_from("<BBHIddIII", b)
    assert (kind, version, frame, n, w, h) == (1, 1, 7, 2, 640, 480)
    assert (ts, published) == (0.28, 123.5)
    assert np.frombuffer(b, "<f8", 2, 40).tolist() == [3, 1_000_001]
    assert np.frombuffer(b, "<f4", 2, 56).tolist() == [10.5, 20.0]
    assert np.frombuffer(b, "<f4", 2, 64).tolist() == [5.0, 6.25]
    assert np.frombuffer(b, "|u1", 2, 72).tolist() == [1, 0]


# The canvas pixel at each of the drawn frame's active people, against the colour the
# page gives their id (an exact fill: the dots are squares drawn without smoothing)
_PROBE = """(() => {
  const v = window.viewState;
  if (!v.ids || v.drawnFrame !== v.frame) return null;
  const ctx = document.getElementById('view').getContext('2d');
  const pal = ['#00a0e6', '#e9b456', '#739e00', '#42e4f0', '#b27200', '#005ed5', '#a779cc',
               '#ffffff'].map(h => [1, 3, 5].map(i => parseInt(h.slice(i, i + 2), 16)));
  let checked = 0, hit = 0;
  for (let i = 0; i < v.ids.length && checked < 40; i++) {
    if (v.state[i] !== 1) continue;
    const x = Math.round(v.x[i] * v.scale), y = Math.round(v.y[i] * v.scale);
    const p = ctx.getImageData(x, y, 1, 1).data, want = pal[v.ids[i] % 8];
    checked++;
    if (Math.abs(p[0] - want[0]) + Math.abs(p[1] - want[1]) + Math.abs(p[2] - want[2]) < 12) hit++;
  }
  return {frame: v.frame, checked, hit, people: v.people, drawn: v.drawn};
})()"""


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="needs Debian's chromium (scripts/test "
                    "installs it)")
def test_the_page_shows_the_tracks_the_counts_and_recovers_from_a_merger_restart(tmp_path):
    scene = tmp_path / "scene"
    r = subprocess.run([sys.executable, "-m", "crowdtrack", "synth", "crossing", "--out",
                        str(scene), "--frames", "90", "--size", "640x400", "--target-size",
                        "12", "--people", "90"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    video = next(scene.glob("video.*"))
    conf = tmp_path / "view.toml"
    conf.write_text(TrackerConfig(counting={
        "zones": [{"name": "left", "polygon": [[0, 0], [320, 0], [320, 400], [0, 400]]}],
        "lines": [{"name": "middle", "a": [320, 0], "b": [320, 400]}]}).to_toml())
    tiles = ["--stream", "viewtest", "--tiles", "1x1"]
    merger = ["merger", *tiles, "--config", str(conf), "--checkpoint", str(tmp_path / "m.ckpt")]
    port = free_port()
    with Live(tmp_path, "viewtest", "merger", "tracker", "ingest", "view") as live:
        live.start("view", ["view", "viewtest", "--port", str(port), "--config", str(conf)])
        live.start("merger", merger)
        live.start("tracker", ["tracker", *tiles, "--config", str(conf), "--tile", "0"])
        ingest = live.start("ingest", ["ingest", str(video), *tiles, "--seeds",
                                       str(scene / "seeds.csv"), "--rate", "8"])
        assert poll_until(lambda: f"127.0.0.1:{port}" in live.log("view"), 60), \
            live.log("view")
        with Browser(tmp_path) as b:
            b.goto(f"http://127.0.0.1:{port}/")
            b.wait("window.viewState && window.viewState.updates > 3 && "
                   "window.viewState.image !== null", 90)
            probe = b.wait(_PROBE, 30)
            assert probe["checked"] >= 20 and probe["hit"] >= 0.9 * probe["checked"], probe
            assert probe["people"] > 50 and probe["drawn"] >= probe["people"]
            # the counts: the zone and the line in the side panel, and they move on
            b.wait("document.querySelector('#counts tbody').textContent.includes('left')")
            first = b.js("window.viewState.countsFrame")
            b.wait(f"window.viewState.countsFrame > {first + 4}", 30)
            inside = b.js("window.viewState.counts.inside[0]")
            assert 5 < inside < 90
            assert b.js("document.querySelector('#lines tbody').textContent").startswith(
                "middle")
            assert b.wait("document.querySelector('#services tbody').textContent"
                          ".includes('merger')", 10)
            b.screenshot(tmp_path / "view.png")
            # hostile bytes on what the view reads are dropped and counted, nothing breaks
            for tail in ("tracks", "counts", "frames/0", "status/merger/x"):
                live.session.put(f"crowdtrack/viewtest/{tail}", b"\x00 not a message")
            # the merger dies and comes back with its checkpoint: the page goes on
            killed_at = b.js("window.viewState.frame")
            entered = b.js("window.viewState.counts.entered[0]")
            live.procs["merger"].kill()
            live.procs["merger"].wait(10)
            live.start("merger", merger)
            b.wait(f"window.viewState.frame > {killed_at + 8}", 120)
            probe = b.wait(_PROBE, 30)
            assert probe["checked"] >= 20 and probe["hit"] >= 0.9 * probe["checked"], probe
            assert b.js("window.viewState.reconnects") == 0  # the page's socket held
            b.wait(f"window.viewState.countsFrame > {killed_at + 8}", 30)
            # counted on from the checkpoint, not from zero
            assert b.js("window.viewState.counts.entered[0]") >= entered
        assert ingest.wait(120) == 0, live.log("ingest")
    assert "resuming from" in live.log("merger")
    assert "dropped a message on crowdtrack/viewtest" in live.log("view")
    assert "undecodable" in live.log("view")  # the summary at the end
    # the test's own session saw the same stream
    assert max(live.got) == 89


def test_the_view_refuses_bad_settings_in_one_line(tmp_path):
    for args, words in ((["--fps", "0"], "--fps 0"), (["--quality", "5"], "--quality 5")):
        r = subprocess.run([sys.executable, "-m", "crowdtrack", "view", "s", *args,
                            "--port", str(free_port())], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2 and words in r.stderr and r.stderr.count("\n") == 1, r.stderr
    bad = tmp_path / "c.toml"
    bad.write_text('[counting]\nzones = [{name = "a", polygon = [[0, 0], [1, 1]]}]\n')
    r = subprocess.run([sys.executable, "-m", "crowdtrack", "view", "s", "--config", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "polygon" in r.stderr, r.stderr
