"""``crowdtrack synth`` and ``crowdtrack data`` through the console script: every scene
generates, deterministically, and bad options fail with one line and exit code 2."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pytest

from crowdtrack.cli import main
from crowdtrack.datapaths import candidate_roots
from crowdtrack.io.tables import read_ground_truth, read_seeds

SIMULATED = ["marathon", "crossing", "concourse", "stadium"]
REAL = ["grand-central", "ucy-students03", "ucy-zara01"]


def _have_data() -> bool:
    return any((r / "grand_central").is_dir() and (r / "ucy").is_dir() for r in candidate_roots())


def _digest(d) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


@pytest.mark.slow
@pytest.mark.parametrize("scene", SIMULATED + REAL)
def test_every_scene_generates_deterministically(tmp_path, scene, capsys):
    if scene in REAL and not _have_data():
        pytest.skip(f"real data not found in {', '.join(map(str, candidate_roots()))}")
    args = ["synth", scene, "--frames", "6", "--seed", "3"]
    # the second copy in another process, at the same time (the two cores; a separate
    # process also shows that nothing process-wide, like hash seeds, leaks in)
    other = subprocess.Popen([sys.executable, "-m", "crowdtrack", *args, "--out",
                              str(tmp_path / "b")], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert other.wait(300) == 0, other.stderr.read()
    a, b = _digest(tmp_path / "a"), _digest(tmp_path / "b")
    assert set(a) == {"video.mp4", "gt.csv", "seeds.csv", "scene.json"}
    assert a == b
    meta = json.loads((tmp_path / "a" / "scene.json").read_text())
    gt = read_ground_truth(tmp_path / "a" / "gt.csv")
    seeds = read_seeds(tmp_path / "a" / "seeds.csv")
    assert meta["scene"] == scene and meta["frames"] == 6
    assert set(gt.frame.tolist()) == set(range(6))
    assert sorted(seeds.ids.tolist()) == sorted(gt.ids[gt.frame == 0].tolist())
    assert (gt.xy[:, 0] >= 0).all() and (gt.xy[:, 0] < meta["width"]).all()
    assert (gt.xy[:, 1] >= 0).all() and (gt.xy[:, 1] < meta["height"]).all()
    if scene == "stadium":
        assert meta["present_mean"] >= 2000 and (meta["width"], meta["height"]) == (1920, 1080)
    assert f"{scene} " in capsys.readouterr().out


def test_options_change_the_scene(tmp_path):
    out = tmp_path / "s"
    assert main(["synth", "crossing", "--out", str(out), "--people", "60", "--frames", "4",
                 "--size", "480x320", "--target-size", "10", "--fps", "10", "--seed", "1"]) == 0
    meta = json.loads((out / "scene.json").read_text())
    assert (meta["width"], meta["height"], meta["fps"], meta["frames"]) == (480, 320, 10, 4)
    assert 9 <= meta["target_size_px"] <= 11
    assert 20 <= meta["present_mean"] <= 90


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["synth", "grand-central", "--people", "10"], "--people"),
        (["synth", "ucy-zara01", "--fps", "10"], "--fps"),
        (["synth", "ucy-zara01", "--frames", "0"], "--frames"),
        (["synth", "concourse", "--people", "-5"], "people"),
    ],
)
def test_bad_options_fail_with_one_line(tmp_path, capsys, argv, needle):
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and "Traceback" not in err


def test_pets2009_scene(tmp_path, capsys):
    if not any((r / "pets2009" / "vtest.avi").is_file() for r in candidate_roots()):
        pytest.skip(f"PETS 2009 not found in {', '.join(map(str, candidate_roots()))}")
    assert main(["data", "pets2009", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "video.avi").is_file()
    gt, seeds = read_ground_truth(tmp_path / "gt.csv"), read_seeds(tmp_path / "seeds.csv")
    assert sorted(seeds.ids.tolist()) == sorted(set(gt.ids[gt.frame == 0].tolist()))
    assert "PETS 2009" in capsys.readouterr().out


def test_missing_real_data_is_one_line(tmp_path, capsys, monkeypatch):
    import crowdtrack.datapaths as dp

    monkeypatch.setattr(dp, "candidate_roots", lambda: [tmp_path / "nowhere"])
    assert main(["synth", "grand-central", "--frames", "2", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "CROWDTRACK_DATA" in err and "\n" not in err


def test_a_one_frame_scene_has_its_people(tmp_path):
    """One frame has no camera jitter to normalise (it used to throw everyone out)."""
    out = tmp_path / "one"
    assert main(["synth", "crossing", "--out", str(out), "--frames", "1",
                 "--size", "480x320"]) == 0
    gt = read_ground_truth(out / "gt.csv")
    assert len(gt) > 100 and set(gt.frame.tolist()) == {0}
    assert len(read_seeds(out / "seeds.csv").ids) == len(gt)
