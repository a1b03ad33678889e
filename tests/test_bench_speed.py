"""``crowdtrack bench speed`` and the OpenCV KCF baseline script.

The baseline needs opencv-contrib (its own venv, benchmark-only), which CI does not
have: the benchmark is tested for crowdtrack only, with the missing-baseline note;
the baseline script's input handling runs under the dev venv's python (it fails
before it needs ``cv2.legacy``); a full baseline run is tested only where the baseline
venv exists.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from crowdtrack.bench import stages as stages_mod
from crowdtrack.bench.fftfloor import fft_floor, flops_per_transform
from crowdtrack.bench.scaling import count_sizes, density_size
from crowdtrack.bench.speed import DEFAULT_BASELINE_PYTHON, OPENCV_KCF_SCRIPT, probe_baseline
from crowdtrack.bench.stages import STAGE_NAMES, StageClock, patched
from crowdtrack.cli import main


def _kcf(*args: str, python: str = sys.executable) -> subprocess.CompletedProcess:
    return subprocess.run([python, str(OPENCV_KCF_SCRIPT), *args], capture_output=True,
                          text=True, timeout=120)


def test_quick_run_without_baseline_notes_it_and_writes_rows(tmp_path, capsys):
    out = tmp_path / "speed.json"
    missing = tmp_path / "no-venv" / "bin" / "python"
    assert main(["bench", "speed", "--quick", "--scene", "stadium", "--baseline-python",
                 str(missing), "--json", str(out)]) == 0
    captured = capsys.readouterr()
    assert "no OpenCV KCF baseline" in captured.err
    assert "scripts/baseline-env" in captured.out
    assert "ms/target-frame" in captured.out and "e2e frames/s" in captured.out
    d = json.loads(out.read_text())
    assert d["benchmark"] == "speed" and d["baseline"]["available"] is False
    assert d["settings"]["scenes"] == ["stadium"]
    assert [r["tracker"] for r in d["rows"]] == ["crowdtrack", "crowdtrack"]
    assert [r["scene"] for r in d["rows"]] == ["stadium", "stadium"]
    for r, n in zip(d["rows"], (20, 40), strict=True):
        assert abs(r["targets"] - n) <= max(2, 0.1 * n)  # seeded count close to the request
        assert r["frames"] == 4 and r["ms_per_target_frame"] > 0 and r["fps"] > 0
        assert 0 < r["fps_end_to_end"] <= r["fps"]  # decoding included: never faster
        assert r["acc15"] > 0.5 and r["ratio"] is None
    run = d["runs"][0]
    assert "opencv_kcf" not in run and run["crowdtrack"]["eval_common"]["frames"]["last"] == 2
    assert run["crowdtrack"]["threads_env"]["OPENBLAS_NUM_THREADS"] is not None
    ct = run["crowdtrack"]
    assert ct["fps_end_to_end"] == pytest.approx(ct["frames"] / ct["summary"]["seconds"])
    assert run["scene_name"] == "stadium" and run["scene"]["scene"] == "stadium"
    assert not {"stages", "scaling", "fft_floor"} & set(d)


def _no_wrappers_left():
    """The tracker's functions and methods are the originals again (no timing wrapper)."""
    import crowdtrack.tracking.appearance as appearance
    import crowdtrack.tracking.command as command
    import crowdtrack.tracking.patches as patches
    import crowdtrack.tracking.tracker as tracker
    from crowdtrack.io.video import open_video

    assert tracker.features is patches.features and command.open_video is open_video
    for obj in (tracker.features, tracker.solve_bqp, tracker.candidates,
                tracker.Tracker.pair_matrix, tracker.Tracker.detect, appearance.KCF.respond,
                tracker.MotionPeaks.__call__, tracker.Dynamics.advance):
        assert not hasattr(obj, "__wrapped__"), obj


@pytest.mark.slow
def test_quick_stages_profile_both_scenes_and_adds_up(tmp_path, capsys):
    out = tmp_path / "speed.json"
    assert main(["bench", "speed", "--quick", "--targets", "20", "--stages",
                 "--baseline-python", str(tmp_path / "none"), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "features" in text and "appearance" in text and "other" in text
    d = json.loads(out.read_text())
    assert [r["scene"] for r in d["rows"]] == ["stadium", "crossing"]  # the default: both
    assert [p["scene"] for p in d["stages"]] == ["stadium", "crossing"]
    for p in d["stages"]:
        ms = p["ms_per_frame"]
        assert list(ms) == list(STAGE_NAMES) and all(v >= 0 for v in ms.values())
        timed = sum(v for k, v in ms.items() if k != "other")
        assert timed <= p["total_ms_per_frame"] * (1 + 1e-9)
        assert sum(ms.values()) == pytest.approx(p["total_ms_per_frame"])
        assert p["total_ms_per_frame"] == pytest.approx(1e3 * p["seconds"] / p["frames"])
        assert p["frames"] == 4 and p["missing"] == [] and p["decode_source"] == "in run"
        for stage in ("decode", "features", "appearance", "candidates", "pairs", "solve",
                      "dynamics"):
            assert p["calls"][stage] >= 1, stage
    _no_wrappers_left()


def test_stage_clock_counts_nested_time_once(monkeypatch):
    ticks = iter([0.0, 2.0, 5.0, 6.0, 10.0, 11.0])  # fake perf_counter: no real timing
    monkeypatch.setattr(stages_mod.time, "perf_counter", lambda: next(ticks))
    clock = StageClock()
    inner = clock.wrap("inner", lambda x: x + 1)
    outer = clock.wrap("outer", lambda x: inner(x) * 2)
    assert outer(1) == 4  # outer 0..2 and 5..6, inner 2..5
    assert inner(0) == 1  # inner 10..11
    assert clock.seconds == {"outer": 3.0, "inner": 4.0}
    assert clock.calls == {"outer": 1, "inner": 2}


def test_patched_skips_missing_names_and_restores_on_error():
    from crowdtrack.tracking.tracker import Tracker

    original = Tracker.__dict__["pair_matrix"]
    table = (("pairs", "crowdtrack.tracking.tracker", "Tracker.pair_matrix", "call"),
             ("x", "crowdtrack.tracking.tracker", "Tracker.no_such_method", "call"),
             ("x", "crowdtrack.tracking.tracker", "NoSuchClass.f", "call"),
             ("x", "crowdtrack.no_such_module", "f", "call"))
    with pytest.raises(RuntimeError), patched(StageClock(), table) as info:
        assert Tracker.__dict__["pair_matrix"] is not original
        assert info["patched"] == ["crowdtrack.tracking.tracker:Tracker.pair_matrix"]
        assert len(info["missing"]) == 3
        raise RuntimeError("boom")
    assert Tracker.__dict__["pair_matrix"] is original
    _no_wrappers_left()


@pytest.mark.slow
def test_quick_scaling_with_fft_floor_and_plot(tmp_path, capsys):
    out, png = tmp_path / "speed.json", tmp_path / "scaling.png"
    assert main(["bench", "speed", "--quick", "--targets", "20", "--scene", "crossing",
                 "--scaling", "--fft-floor", "--plot", str(png), "--baseline-python",
                 str(tmp_path / "none"), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ratio to first" in text and "GFLOP/s" in text
    d = json.loads(out.read_text())
    assert [r["scene"] for r in d["rows"]] == ["crossing"]  # the comparison ran too
    sc = d["scaling"]
    assert sc["scene"] == "crossing" and sc["frames"] == 4 and sc["plot"] == str(png)
    dens, count = sc["fixed_density"], sc["fixed_count"]
    assert [p["people_requested"] for p in dens] == [20, 40]
    assert len(count) + len(sc["skipped"]) == 3 and len(count) >= 2
    assert (count[0]["width"], count[0]["height"]) == (640, 360)
    assert [p["density_factor"] for p in count] == [1, 2, 4][:len(count)]
    for series in (dens, count):
        assert series[0]["ratio"] == 1.0
        for p in series:
            assert p["ms_per_target_frame"] > 0 and p["frames"] == 4
            assert p["width"] % 16 == 0 or (p["width"], p["height"]) == (640, 360)
            assert p["ratio"] == pytest.approx(p["ms_per_target_frame"]
                                               / series[0]["ms_per_target_frame"])
    # a fixed count on a smaller image is denser
    assert count[1]["density_per_mpx"] > count[0]["density_per_mpx"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(d["fft_floor"]["rows"]) == 32


def test_fft_floor_alone_runs_nothing_else(tmp_path, capsys):
    out = tmp_path / "speed.json"
    assert main(["bench", "speed", "--quick", "--fft-floor", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "us/transform" in text and "ms/target-frame" not in text
    d = json.loads(out.read_text())
    assert not {"rows", "runs", "stages", "scaling", "baseline"} & set(d)
    rows = d["fft_floor"]["rows"]
    assert len(rows) == 2 * 2 * 2 * 2 * 2  # W, B, shape, transform, workers
    assert {(r["window"], r["batch"]) for r in rows} == {(24, 16), (24, 4), (32, 16), (32, 4)}
    for r in rows:
        assert r["transforms"] == r["batch"] * r["channels"]
        assert r["gflops"] == pytest.approx(
            flops_per_transform(r["window"]) / (r["us_per_transform"] * 1e-6) / 1e9)


def test_fft_floor_rows_and_flop_count():
    assert flops_per_transform(32) == 2.5 * 1024 * 10
    rows = fft_floor(windows=(8,), batches=(2,), workers=(1,), min_seconds=0.0, repeats=1)
    assert [(r["transform"], r["shape"]) for r in rows] == [
        ("rfft2", "(B, 3, W, W)"), ("irfft2", "(B, 3, W, W)"),
        ("rfft2", "(B, W, W)"), ("irfft2", "(B, W, W)")]
    assert all(r["us_per_transform"] > 0 and r["gflops"] > 0 for r in rows)


def test_scaling_sizes_are_16_9_multiples_of_16():
    sizes = [density_size(n, 480.0) for n in (300, 600, 1250, 2500, 5000)]
    for (w, h), n in zip(sizes, (300, 600, 1250, 2500, 5000), strict=True):
        assert w % 16 == 0 and h % 16 == 0
        assert w / h == pytest.approx(16 / 9, rel=0.03)
        assert n / (w * h / 1e6) == pytest.approx(480.0, rel=0.05)
    assert count_sizes((1920, 1080), (1, 2, 4)) == [(1920, 1080), (1360, 768), (960, 544)]


@pytest.mark.parametrize("argv, message", [
    (["--scene", "stadium,mall"], "unknown scene 'mall'"),
    (["--scene", ""], "unknown scene"),
])
def test_bad_scene_is_a_usage_error(capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "speed", *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_plot_without_scaling_is_one_line_error(tmp_path, capsys):
    assert main(["bench", "speed", "--quick", "--plot", str(tmp_path / "p.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--plot" in err[0] and "--scaling" in err[0]


def test_bad_targets_list_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "speed", "--targets", "100,abc"])
    assert exc.value.code == 2
    assert "comma-separated" in capsys.readouterr().err


@pytest.mark.parametrize("content, message", [
    (None, "no such seeds file"),
    ("", "empty file"),
    ("id,x,y\n1,2,3\n", "missing column(s) w,h"),
    ("id,x,y,w,h\n", "no seeds"),
    ("id,x,y,w,h\n1,10,10,abc,16\n", "line 2: column 'w': 'abc' is not a finite number"),
    ("id,x,y,w,h\n1,10,10,0,16\n", "line 2: column 'w': 0 must be > 0"),
    ("id,x,y,w,h\n1.5,10,10,16,16\n", "column 'id': '1.5' is not an integer"),
    ("id,x,y,w,h\n1,10,10,16,16\n1,20,20,16,16\n", "line 3: id 1 repeats line 2"),
])
def test_baseline_script_rejects_bad_seeds_in_one_line(tmp_path, content, message):
    seeds = tmp_path / "seeds.csv"
    if content is not None:
        seeds.write_text(content)
    r = _kcf(str(tmp_path / "video.mp4"), "--seeds", str(seeds), "--out", str(tmp_path / "t.csv"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("opencv_kcf: error: ")
    assert message in lines[0]


def test_baseline_script_without_contrib_says_how_to_get_it(tmp_path):
    pytest.importorskip("cv2")
    import cv2

    if hasattr(getattr(cv2, "legacy", None), "TrackerKCF_create"):
        pytest.skip("this cv2 has cv2.legacy.TrackerKCF")
    seeds = tmp_path / "seeds.csv"
    seeds.write_text("id,x,y,w,h\n1,10,10,16,16\n")
    r = _kcf(str(tmp_path / "video.mp4"), "--seeds", str(seeds), "--out", str(tmp_path / "t.csv"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "scripts/baseline-env" in r.stderr


@pytest.mark.skipif(not probe_baseline(DEFAULT_BASELINE_PYTHON)[0],
                    reason="no baseline venv (scripts/baseline-env); it is benchmark-only")
def test_baseline_script_tracks_a_tiny_scene(tmp_path, capsys):
    from crowdtrack.eval import evaluate
    from crowdtrack.io.tables import read_ground_truth, read_tracks

    scene = tmp_path / "s"
    assert main(["synth", "crossing", "--out", str(scene), "--people", "20", "--frames", "5",
                 "--size", "400x300", "--seed", "1"]) == 0
    capsys.readouterr()
    out, js = tmp_path / "kcf.csv", tmp_path / "kcf.json"
    r = _kcf(str(scene / "video.mp4"), "--seeds", str(scene / "seeds.csv"), "--out", str(out),
             "--frames", "4", "--json", str(js), python=str(DEFAULT_BASELINE_PYTHON))
    assert r.returncode == 0, r.stderr
    timing = json.loads(js.read_text())
    assert timing["frames"] == 4 and timing["ms_per_target_frame"] > 0
    tracks = read_tracks(out)
    assert set(tracks.frame.tolist()) == {0, 1, 2, 3}
    assert len(tracks) == 4 * timing["targets"]
    gt = read_ground_truth(scene / "gt.csv")
    keep = gt.frame < 4
    from dataclasses import replace

    gt = replace(gt, frame=gt.frame[keep], ids=gt.ids[keep], xy=gt.xy[keep], wh=gt.wh[keep])
    assert evaluate(gt, tracks).accuracy[15] > 0.8
