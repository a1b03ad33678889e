"""``crowdtrack track`` end to end on a generated scene, and its one-line input errors."""

from __future__ import annotations

import numpy as np
import pytest

from crowdtrack.cli import main
from crowdtrack.eval import evaluate
from crowdtrack.io.tables import read_ground_truth, read_tracks


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("scene")
    assert main(["synth", "crossing", "--out", str(d), "--people", "80", "--frames", "25",
                 "--size", "480x320", "--target-size", "14", "--seed", "5"]) == 0
    return d


def test_track_follows_a_generated_crowd(scene, tmp_path, capsys):
    out = tmp_path / "tracks.csv"
    assert main(["track", str(scene / "video.mp4"), "--seeds", str(scene / "seeds.csv"),
                 "--out", str(out), "--quiet"]) == 0
    summary = capsys.readouterr().out
    assert "frames/s" in summary and "targets" in summary
    tracks = read_tracks(out)
    gt = read_ground_truth(scene / "gt.csv")
    assert set(tracks.frame.tolist()) == set(range(25))
    seeded = set(gt.ids[gt.frame == 0].tolist())
    assert set(tracks.ids[tracks.frame == 0].tolist()) == seeded  # ids kept from the seeds
    assert set(tracks.state.tolist()) <= {"tentative", "active", "lost"}
    # people entering get detected ids, above every seed's; only they are ever tentative
    born = tracks.ids[~np.isin(tracks.ids, list(seeded))]
    assert born.size and born.min() >= 1_000_000
    assert np.all(tracks.ids[tracks.state == "tentative"] >= 1_000_000)
    r = evaluate(gt, tracks)
    assert r.accuracy[15] >= 0.9


@pytest.mark.parametrize("terms", ["motion", "proximity,group", "motion,neighbourhood"])
def test_terms_can_be_switched(scene, tmp_path, terms):
    out = tmp_path / "t.csv"
    assert main(["track", str(scene / "video.mp4"), "--seeds", str(scene / "seeds.csv"),
                 "--out", str(out), "--terms", terms, "--frames", "5", "--quiet",
                 "--appearance", "ncc", "--no-speedup"]) == 0
    assert read_tracks(out).frame.max() == 4


def test_print_config_round_trips(tmp_path, capsys):
    assert main(["track", "--print-config"]) == 0
    text = capsys.readouterr().out
    p = tmp_path / "c.toml"
    p.write_text(text.replace("weight = 0.3", "weight = 0.4", 1))
    assert main(["track", "--config", str(p), "--print-config"]) == 0
    assert "weight = 0.4" in capsys.readouterr().out


def _bad_seeds(tmp_path, text):
    p = tmp_path / "seeds.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("seeds", "needle"),
    [
        ("id,x,y,w\n1,10,10,12\n", "missing column 'h'"),
        ("id,x,y,w,h\n1,nan,10,12,12\n", "not a finite number"),
        ("id,x,y,w,h\n1,10,10,12,12\n1,20,20,12,12\n", "duplicate id 1"),
        ("id,x,y,w,h\n1,10,10,12,12\n2,900,10,12,12\n", "outside the 480x320 video"),
    ],
)
def test_bad_seeds_fail_with_one_line_and_write_nothing(scene, tmp_path, capsys, seeds, needle):
    out = tmp_path / "tracks.csv"
    code = main(["track", str(scene / "video.mp4"), "--seeds", str(_bad_seeds(tmp_path, seeds)),
                 "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and needle in err and "\n" not in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize("video", ["missing.mp4", "empty.mp4", "text.mp4"])
def test_bad_video_fails_with_one_line(scene, tmp_path, capsys, video):
    (tmp_path / "empty.mp4").write_bytes(b"")
    (tmp_path / "text.mp4").write_text("not a video\n" * 10)
    out = tmp_path / "tracks.csv"
    code = main(["track", str(tmp_path / video), "--seeds", str(scene / "seeds.csv"),
                 "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and video in err and "\n" not in err
    assert not out.exists()


def test_bad_config_names_the_key(tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_text("[motion]\nweight = -1\n")
    assert main(["track", "--config", str(p), "--print-config"]) == 2
    assert "motion.weight" in capsys.readouterr().err
    p.write_text("[motoin]\nweight = 1\n")
    assert main(["track", "--config", str(p), "--print-config"]) == 2
    assert "motoin" in capsys.readouterr().err
