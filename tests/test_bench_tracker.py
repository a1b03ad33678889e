"""``crowdtrack bench tracker`` runs the ablation, prints its table and writes JSON and a plot."""

from __future__ import annotations

import json

import pytest

from crowdtrack.bench.tracker import ABLATION
from crowdtrack.cli import main


@pytest.mark.slow
def test_ablation_on_a_small_scene(tmp_path, capsys):
    scene = tmp_path / "s"
    assert main(["synth", "crossing", "--out", str(scene), "--people", "40", "--frames", "6",
                 "--size", "400x300", "--seed", "2"]) == 0
    capsys.readouterr()
    out = tmp_path / "r.json"
    png = tmp_path / "acc.png"
    assert main(["bench", "tracker", str(scene), "--frames", "4", "--dense-frames", "2",
                 "--ablation", "--json", str(out), "--plot", str(png)]) == 0
    table = capsys.readouterr().out
    for name in ABLATION:
        assert name in table
    runs = json.loads(out.read_text())["runs"]
    assert [r["config"] for r in runs] == list(ABLATION)
    assert all(r["eval"]["accuracy"]["acc@15"] > 0.5 for r in runs)
    assert png.read_bytes()[:4] == b"\x89PNG"
