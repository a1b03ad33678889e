"""The lifecycle benchmarks' pure helpers (``crowdtrack bench failover`` and ``soak``).

The benchmarks themselves run real processes for minutes to an hour; here only what
they compute from their inputs: agreement with the uninterrupted run, ids kept and
lost, the worker log's take-over lines, ids re-issued, ids on several people,
memory summaries, births from ground truth, and a tiny long scene.
"""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np

from crowdtrack.bench.failover import ids_kept, ids_lost, point_agreement, took_over
from crowdtrack.bench.longscene import block_jitter, bounce, write_long_scene
from crowdtrack.bench.procs import births_rows, rss_kib
from crowdtrack.bench.soak import (
    StreamRecorder,
    alive_per_frame,
    ids_reissued,
    people_per_id,
    summarise_rss,
)
from crowdtrack.io.tables import Tracks, read_births, read_ground_truth, read_seeds


def _tracks(rows):
    """Tracks from ``(frame, id, x, y)`` rows."""
    a = np.array(rows, dtype=np.float64).reshape(-1, 4)
    n = len(a)
    return Tracks(frame=a[:, 0].astype(np.int64), ids=a[:, 1].astype(np.int64), xy=a[:, 2:4],
                  wh=np.full((n, 2), 10.0), score=np.ones(n))


def test_point_agreement_counts_radii_and_missing_points():
    ref = _tracks([(0, 1, 0, 0), (1, 1, 0, 0), (1, 2, 50, 50), (2, 2, 50, 50)])
    run = _tracks([(0, 1, 0.1, 0), (1, 1, 1.0, 0), (1, 2, 60, 50)])  # (2, 2) missing
    a = point_agreement(ref, run)
    assert a["points"] == 4 and a["missing"] == 1
    assert a["within_0.5px"] == 0.25 and a["within_2px"] == 0.5 and a["within_15px"] == 0.75
    assert a["max_px"] == 10.0
    assert point_agreement(ref, run, after=1)["points"] == 1


def test_ids_kept_needs_every_later_frame_within_radius_and_lost_ids_are_listed():
    ref = _tracks([(5, 1, 0, 0), (6, 1, 1, 0), (7, 1, 2, 0),
                   (5, 2, 100, 0), (6, 2, 100, 0), (7, 2, 100, 0),
                   (5, 3, 200, 0),  # ends at the kill frame: not counted
                   (6, 4, 300, 0)])  # born after the kill frame: not counted
    run = _tracks([(5, 1, 0, 0), (6, 1, 1, 0), (7, 1, 3, 0),
                   (5, 2, 100, 0), (6, 2, 100, 0), (7, 2, 140, 0), (5, 3, 200, 0)])
    assert ids_kept(ref, run, 5) == {"ids": 2, "kept": 1, "share": 0.5}
    assert ids_lost(ref, run) == [4]
    assert ids_kept(ref, run, 99)["share"] is None


def test_took_over_reads_the_worker_log():
    log = ("tracker: tile 1 assigned to this worker after frame 80\n"
           "tracker: frame 85: took over tile 1 (149 targets, 148 models from its checkpoint)\n"
           "tracker: frame 86: took over tile 3 (12 targets, 12 models from its checkpoint)\n")
    assert took_over(log) == {1: 85, 3: 86}
    assert took_over("nothing here") == {}


def test_births_rows_take_each_later_id_at_its_first_frame():
    frame = np.array([0, 0, 1, 1, 2, 2, 3])
    ids = np.array([1, 2, 1, 3, 3, 4, 4])
    xy = np.arange(14, dtype=float).reshape(7, 2)
    wh = np.full((7, 2), 12.0)
    rows = births_rows(frame, ids, xy, wh)
    assert [r.split(",")[:2] for r in rows] == [["1", "3"], ["2", "4"]]
    assert rows[0] == "1,3,6.000,7.000,12.00,12.00"
    assert births_rows(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)),
                       np.zeros((0, 2))) == []


def test_ids_reissued_after_an_end_or_a_gap_but_not_over_dropped_frames():
    # id 1: present 0-2, ended at 2, back at 4 (after its end, and after a gap);
    # id 2: present 0-2, absent at 3 (a frame of the stream), back at 4 (after a gap);
    # id 5: present at 5 and 7, frame 6 missing from the stream (dropped): no gap
    rows = [(0, 1, 1), (1, 1, 1), (2, 1, 3), (4, 1, 1),
            (0, 2, 1), (1, 2, 1), (2, 2, 1), (3, 9, 1), (4, 2, 1),
            (5, 5, 1), (7, 5, 1)]
    f, i, s = (np.array(c) for c in zip(*rows, strict=True))
    r = ids_reissued(f, i, s)
    assert r["after_end"] == 1 and r["after_gap"] == 2 and r["examples"] == [1, 2]
    clean = ids_reissued(np.array([0, 1, 2]), np.array([7, 7, 7]), np.array([1, 1, 3]))
    assert clean == {"after_end": 0, "after_gap": 0, "examples": []}


def test_alive_per_frame_leaves_out_ended_rows():
    a = alive_per_frame(np.array([0, 0, 1, 1, 1]), np.array([1, 3, 1, 2, 0]), 3)
    assert a.tolist() == [1, 3, 0]


def test_people_per_id_finds_an_id_carried_to_a_later_person():
    # person 10 walks frames 0-2 and leaves; person 20 appears at frame 4; track 1
    # follows 10, then shows up on 20 (an id carried over); track 2 stays on person 30
    gt_rows = [(0, 10, 0, 0), (1, 10, 1, 0), (2, 10, 2, 0), (4, 20, 100, 0), (5, 20, 101, 0)]
    gt_rows += [(f, 30, 300, 0) for f in range(6)]
    tr_rows = [(0, 1, 0, 0, 1), (1, 1, 1, 0, 1), (2, 1, 2, 0, 1), (4, 1, 100, 0, 1),
               (5, 1, 101, 0, 1)] + [(f, 2, 301, 0, 1) for f in range(6)]
    tr_rows += [(5, 3, 500, 0, 1)]  # matches nobody
    gt = sorted(gt_rows)
    tr = sorted(tr_rows)
    g = {k: np.array(v) for k, v in zip(("frame", "id", "x", "y"), zip(*gt, strict=True),
                                         strict=True)}
    t = {k: np.array(v) for k, v in zip(("frame", "id", "x", "y", "state"),
                                         zip(*tr, strict=True), strict=True)}
    r = people_per_id(t, g)
    assert r["ids_matched"] == 2
    assert r["ids_on_several_people"] == 1 and r["ids_carried_to_a_later_person"] == 1
    assert abs(r["matched_share"] - 11 / 12) < 1e-9


def test_summarise_rss_and_rss_of_this_process():
    samples = [{"t": 0.0, "rss": {"a": 100, "b": 50}}, {"t": 10.0, "rss": {"a": 300, "b": None}},
               {"t": 20.0, "rss": {"a": 200}}]
    s = summarise_rss(samples)
    assert s["a"] == {"start_kib": 100, "start_t": 0.0, "max_kib": 300, "end_kib": 200,
                      "end_t": 20.0, "growth_kib": 100}
    assert s["b"]["growth_kib"] == 0
    mine = rss_kib(os.getpid())
    assert mine is not None and mine > 1000
    assert rss_kib(2**31 - 1) is None


class _Msg(SimpleNamespace):
    def __len__(self) -> int:
        return len(self.ids)


def test_stream_recorder_keeps_the_first_copy_of_a_frame():
    rec = StreamRecorder()
    for f, ids in ((1, [3, 2]), (0, [1]), (1, [9])):  # frame 1 re-sent (a merger restart)
        n = len(ids)
        rec(_Msg(frame=f, ids=np.array(ids), x=np.zeros(n), y=np.ones(n),
                 state=np.ones(n, np.uint8)))
    a = rec.arrays()
    assert a["frame"].tolist() == [0, 1, 1] and a["id"].tolist() == [1, 2, 3]
    assert rec.last_frame == 1 and sorted(rec.arrived) == [0, 1]


def test_bounce_and_block_jitter_stay_in_range():
    x = np.array([-5.0, 0.0, 3.0, 10.0, 12.0, 25.0])
    assert bounce(x, 0, 10).tolist() == [5.0, 0.0, 3.0, 10.0, 8.0, 5.0]
    j = block_jitter(650, 0.5, np.random.default_rng(0), block=300)
    assert j.shape == (650, 2)
    assert np.allclose(j[[0, 299, 300, 599]], 0.0, atol=1e-6)  # pinned at block ends
    assert abs(j[:300].std(axis=0) - 0.5).max() < 1e-6


def test_a_tiny_long_scene_has_seeds_births_and_ground_truth(tmp_path):
    s = write_long_scene("crossing", tmp_path, people=20, frames=30, width=320, height=180,
                         target_size=7.0, fps=10.0, seed=1)
    assert (tmp_path / "video.mp4").stat().st_size > 0
    gt = read_ground_truth(tmp_path / "gt.csv")
    seeds = read_seeds(tmp_path / "seeds.csv")
    assert set(seeds.ids.tolist()) == set(gt.ids[gt.frame == 0].tolist())
    assert s["frames"] == 30 and s["people"] == len(np.unique(gt.ids))
    rows = births_rows(gt.frame, gt.ids, gt.xy, gt.wh)
    if rows:  # the births file is every later arrival at its first frame
        births = read_births(tmp_path / "births.csv")
        assert births.ids.tolist() == [int(r.split(",")[1]) for r in rows]
    assert s["births"] == len(rows)
