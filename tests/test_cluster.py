"""Failover, rebalancing and tile hosting as state machines, in process: the merger's
TileSchedule and the worker's TileHosting driven message by message, no zenoh, no
threads, no clock (the time is an argument)."""

from __future__ import annotations

import numpy as np

from crowdtrack.cluster.hosting import Listen, TileHosting, Unlisten, left_behind
from crowdtrack.cluster.schedule import Order, Seen, TileSchedule
from crowdtrack.wire.pipeline import Assign, Move


def _seen(tokens, workers=()):
    return Seen.of(tokens, workers)


def _assign(o: Order) -> Assign:
    return Assign(stream="s", frame=o.frame, tile=o.tile, worker=o.worker, checkpoint=b"",
                  source=o.source)


# ---------------------------------------------------------------- the merger's schedule


def test_a_dead_workers_tile_goes_to_the_least_loaded_worker_and_only_its_answers_count():
    s = TileSchedule(4)
    start = _seen([(0, "a"), (1, "a"), (2, "b"), (3, "c")])
    assert s.tick(5, start, now=0.0) == []  # every tile served, loads 2/1/1: no move
    assert s.accepts(6, 3, "c")
    dead_c = _seen([(0, "a"), (1, "a"), (2, "b")])
    orders = s.tick(6, dead_c, now=1.0)
    assert orders == [Order(tile=3, worker="b", frame=6)]  # b has 1 tile, a has 2
    assert s.failovers == 1
    assert s.owners() == ((3, "b"),)
    assert not s.accepts(7, 3, "c") and s.accepts(7, 3, "b")
    assert s.accepts(6, 3, "c")  # frames before the failover: the old worker's
    # the merger does not wait for tile 3 until b declares it
    assert s.expected([7], dead_c) == {7: {0, 1, 2}}
    assert s.tick(7, dead_c, now=1.5) == []  # repeated only after `resend` s
    assert s.tick(8, dead_c, now=2.1) == [Order(tile=3, worker="b", frame=8)]
    assert s.failovers == 1  # the same failover, sent again
    adopted = _seen([(0, "a"), (1, "a"), (2, "b"), (3, "b")])
    assert s.tick(9, adopted, now=2.2) == []
    assert s.expected([10], adopted) == {10: {0, 1, 2, 3}}


def test_an_assigned_worker_that_dies_too_passes_the_tile_on_at_once():
    s = TileSchedule(2)
    s.tick(1, _seen([(0, "a"), (1, "b")], ["a", "b", "c"]), now=0.0)
    assert s.tick(2, _seen([(0, "a")], ["a", "c"]), now=0.1) == [Order(1, "c", 2)]
    # c dies before adopting: at once to a (no wait for the resend interval)
    assert s.tick(3, _seen([(0, "a")], ["a"]), now=0.2) == [Order(1, "a", 3)]
    assert s.owners() == ((1, "a"),)


def test_a_paused_worker_coming_back_neither_counts_nor_is_waited_for():
    """Its tile went to another worker while it was stopped; when its tokens return it
    still declares the tile, but only the new owner's answers count and are waited for."""
    s = TileSchedule(2)
    s.tick(1, _seen([(0, "a"), (1, "b")]), now=0.0)
    s.tick(2, _seen([(0, "a")], ["a"]), now=1.0)  # b paused: its tokens are gone
    back = _seen([(0, "a"), (1, "a"), (1, "b")], ["a", "b"])
    assert s.holders(back) == {0: {"a"}, 1: {"a"}}
    assert s.expected([4], back) == {4: {0, 1}}
    assert s.accepts(4, 1, "a") and not s.accepts(4, 1, "b")
    # b serves nothing (its token for tile 1 does not count): a tile moves back to it
    assert s.tick(4, back, now=2.0) == [Order(1, "b", 4, "a")]


def test_a_worker_that_joins_gets_a_tile_handed_over_at_a_frame_every_state_names():
    s = TileSchedule(4)
    two = _seen([(t, "a") for t in range(4)], ["a"])
    assert s.tick(10, two, now=0.0) == []
    joined = _seen([(t, "a") for t in range(4)], ["a", "b"])
    orders = s.tick(11, joined, now=1.0)
    assert orders == [Order(tile=3, worker="b", frame=11, source="a")]
    assert s.rebalanced == 1
    assert s.moves() == ()  # not before b is ready
    assert s.tick(12, joined, now=1.5) == []
    assert s.tick(13, joined, now=2.0) == [Order(3, "b", 13, "a")]  # repeated every second
    # b holds tile 3's crops from frame 12: the hand-over is 2 frames after the last merged
    assert s.ready(3, "b", 12, last=13) == 15
    assert s.ready(3, "b", 12, last=14) is None  # fixed once
    assert s.moves() == ((3, 15, "b"),)
    assert s.accepts(14, 3, "a") and not s.accepts(14, 3, "b")
    assert s.accepts(15, 3, "b") and not s.accepts(15, 3, "a")
    assert s.expected([14, 15], joined) == {14: {0, 1, 2, 3}, 15: {0, 1, 2, 3}}
    assert s.tick(14, joined, now=2.5) == []  # in flight: nothing else decided
    moved = _seen([(0, "a"), (1, "a"), (2, "a"), (3, "b")], ["a", "b"])
    # the move is complete (b answers from 15) and, 3 tiles against 1, the next decided
    assert s.tick(15, moved, now=3.0) == [Order(2, "b", 15, "a")]
    assert s.owners() == ((3, "b"),) and s.moves() == ()
    assert s.rebalanced == 2


def test_a_move_is_given_up_when_the_new_worker_dies_or_stays_silent():
    s = TileSchedule(2, move_timeout=5.0)
    joined = _seen([(0, "a"), (1, "a")], ["a", "b"])
    assert s.tick(1, joined, now=0.0) == [Order(1, "b", 1, "a")]
    # b not ready after 5 s: that move is given up, and the next one decided at once
    assert s.tick(2, joined, now=6.0) == [Order(1, "b", 2, "a")]
    assert s.rebalanced == 2
    assert s.ready(1, "b", 3, last=3) == 5
    gone = _seen([(0, "a"), (1, "a")], ["a"])
    # b died after the source read the move (last >= first - 1): the tile fails over
    assert s.tick(4, gone, now=6.2) == []  # a still serves it
    assert s.moves() == ()
    assert s.expected([5], gone) == {5: {0, 1}}  # a still declares it: a serves it


def test_a_restarted_merger_restores_the_moves_of_its_last_state():
    s = TileSchedule(2)
    seen = _seen([(0, "a"), (1, "a"), (1, "b")], ["a", "b"])
    s.restore([(1, 20, "b")], last=18, seen=seen, now=0.0)
    assert s.moves() == ((1, 20, "b"),)
    assert s.accepts(19, 1, "a") and s.accepts(20, 1, "b") and not s.accepts(20, 1, "a")


# ---------------------------------------------------------------- the worker's hosting


def test_a_dead_tile_given_to_a_worker_is_listened_to_then_adopted():
    h = TileHosting("w", {0: "tracker 0"})
    assert h.assigned(Assign(stream="s", frame=7, tile=1, worker="w")) == [Listen(1)]
    assert h.assigned(Assign(stream="s", frame=8, tile=1, worker="w")) == []  # repeated
    assert h.waited() == [0]
    assert h.adoptable(lambda t: False) == []
    (t, a), = h.adoptable(lambda t: t == 1)
    assert t == 1 and a.frame == 7
    h.serve(1, "tracker 1")
    assert h.serving == {0: "tracker 0", 1: "tracker 1"} and not h.pending
    assert h.unserved({2}, set()) == {2}


def test_a_tile_given_to_another_worker_instead_is_let_go():
    h = TileHosting("w")
    assert h.idle
    h.assigned(Assign(stream="s", frame=3, tile=0, worker="w"))
    assert not h.idle and h.waited() == [0]
    assert h.unserved(set(), set()) == {0}  # pending: its hand-offs will not come
    assert h.assigned(Assign(stream="s", frame=4, tile=0, worker="x")) == [Unlisten(0)]
    assert h.idle
    assert h.assigned(Assign(stream="s", frame=5, tile=1, worker="x")) == []  # not ours


def test_a_tile_moving_here_says_ready_once_per_assign_and_is_taken_at_the_hand_over():
    h = TileHosting("w")
    move = Assign(stream="s", frame=10, tile=2, worker="w", source="v")
    assert h.assigned(move) == [Listen(2, checkpoints=True)]
    assert h.ready_due({}) == []  # no crop yet
    assert h.ready_due({2: 11}) == [(2, 11)]
    assert h.ready_due({2: 11}) == []
    assert h.assigned(move) == []  # the merger repeats it: it did not get the Ready
    assert h.ready_due({2: 11}) == [(2, 11)]
    m = Move(tile=2, first=13, worker="w")
    assert h.takes([m], 12) == [] and h.takes([m], 13) == [m]
    h.serve(2, "tracker 2")
    assert h.serving == {2: "tracker 2"} and not h.incoming


def test_a_served_tile_is_released_at_its_hand_over_or_let_go_when_given_away():
    h = TileHosting("v", {0: "t0", 1: "t1", 2: "t2"})
    m = Move(tile=2, first=13, worker="w")
    assert h.releases([m], 12) == [] and h.releases([m], 13) == [m]
    assert h.stop(2) == "t2"
    # while paused, tile 1 went to x: the State's owners say so
    assert h.given_away([(1, "x"), (0, "v")], []) == [1]
    # a tile the owners name another worker for, but moving here: kept
    assert h.given_away([(0, "x")], [Move(tile=0, first=20, worker="v")]) == []


def test_a_failed_move_turns_into_an_adoption():
    h = TileHosting("w")
    h.assigned(Assign(stream="s", frame=10, tile=2, worker="w", source="v"))
    # the source died: the merger assigns the tile to this worker as a dead tile
    assert h.assigned(Assign(stream="s", frame=12, tile=2, worker="w")) == [Listen(2)]
    assert 2 in h.pending and 2 not in h.incoming


def test_left_behind_when_the_merger_is_past_the_frame_without_its_state():
    assert not left_behind([4, 5], 5)
    assert not left_behind([3, 4], 5)
    assert left_behind([6], 5)


def test_the_source_dying_before_the_hand_over_is_fixed_fails_the_tile_over():
    s = TileSchedule(2)
    joined = _seen([(0, "a"), (1, "a")], ["a", "b"])
    assert s.tick(1, joined, now=0.0) == [Order(1, "b", 1, "a")]
    # a dies before b is ready: the move is dropped, both tiles go to b as dead tiles
    assert s.tick(2, _seen([], ["b"]), now=0.5) == [Order(0, "b", 2), Order(1, "b", 2)]
    assert s.moves() == () and s.owners() == ((0, "b"), (1, "b"))


# ---------------------------------------------------------------- the services' FIFO


def test_the_mailbox_hands_messages_over_in_order_and_counts_a_flood():
    from crowdtrack.net.mailbox import Mailbox
    from crowdtrack.wire.drops import Drops

    logged = []
    drops = Drops("crowdtrack/s/...", logged.append)
    box = Mailbox(3, drops, max_bytes=100)
    for i in range(5):
        box.put("k", i, 10)
    got = []
    assert box.pump(lambda route, msg, n: got.append((route, msg, n)), 0.0) == 3
    assert got == [("k", 0, 10), ("k", 1, 10), ("k", 2, 10)]
    assert drops.counts["inbox full"] == 2 and len(logged) == 1  # the first one logged
    box.put("k", "big", 101)  # more bytes than it may hold
    assert drops.counts["inbox full"] == 3
    box.put("k", "fits", 100)  # the bytes handed over are free again
    assert box.get(0.0) == [("k", "fits", 100)]
    assert box.get(0.01) == []


# ---------------------------------------------------------------- checkpoints in the background


class _SlowLink:
    """A stand-in session whose publishers' first put waits for ``release`` (a link busy
    with a large sample), recording what each key got in order."""

    def __init__(self):
        import threading

        self.release = threading.Event()
        self.busy = threading.Event()  # the first put has begun
        self.got: list[tuple[str, bytes]] = []

    def declare_publisher(self, key, **_):
        link = self

        class Publisher:
            def put(self, payload):
                if not link.busy.is_set():
                    link.busy.set()
                    assert link.release.wait(10)
                link.got.append((key, bytes(payload)))

            def undeclare(self):
                pass

        return Publisher()


def test_the_bulk_sender_returns_at_once_and_sends_the_newest_of_each_key():
    from crowdtrack.net.bulk import BulkSender

    link = _SlowLink()
    with BulkSender(link, log=lambda _: None) as bulk:
        assert bulk.put("ck/0", b"a0") is False
        assert link.busy.wait(10)  # a0 is on the (slow) link
        assert bulk.put("ck/1", b"b1") is False  # each returns at once
        assert bulk.put("ck/0", b"a1") is False
        assert bulk.put("ck/1", b"b2") is True  # b1 still waited: superseded
        assert bulk.pending() == 2 and bulk.superseded == 1
        link.release.set()
    # the exit sent what waited, oldest first (b2 came after a1)
    assert link.got == [("ck/0", b"a0"), ("ck/0", b"a1"), ("ck/1", b"b2")]
    assert bulk.sent == 3 and bulk.pending() == 0


def test_the_bulk_sender_delivers_over_zenoh_beside_the_sessions_other_samples():
    """Through real zenoh sessions on loopback: the megabytes arrive whole, and the
    session's own samples still go while the sender's thread puts them."""
    from crowdtrack.net.bulk import BulkSender
    from crowdtrack.net.options import ZenohOptions
    from crowdtrack.net.qos import PIPELINE, declare_publisher
    from crowdtrack.net.session import free_port, open_session, poll_until

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    got = []
    with open_session(ZenohOptions(listen=(endpoint,))) as rx, \
            open_session(ZenohOptions(connect=(endpoint,))) as tx, \
            rx.declare_subscriber("bulk/**", lambda s: got.append(
                (str(s.key_expr), s.payload.to_bytes()))), \
            declare_publisher(tx, "bulk/small", PIPELINE) as small:
        assert poll_until(lambda: small.matching_status.matching, 20)
        big = [bytes([i]) * (8 << 20) for i in range(3)]
        with BulkSender(tx, log=lambda _: None) as bulk:
            for i, payload in enumerate(big):
                bulk.put(f"bulk/ck/{i}", payload)
            small.put(b"now")
        assert poll_until(lambda: len(got) == 4, 30)
    keys_in = [k for k, _ in got]
    assert sorted(keys_in) == ["bulk/ck/0", "bulk/ck/1", "bulk/ck/2", "bulk/small"]
    assert {k: p for k, p in got if k != "bulk/small"} == {
        f"bulk/ck/{i}": p for i, p in enumerate(big)}


def test_the_merger_keeps_the_newest_checkpoint_of_a_tile_by_frame():
    """Periodic checkpoints go in the background, a hand-over's at once: an older one may
    come after a newer one, and must not replace it."""
    from crowdtrack.merger.service import _Inbox
    from crowdtrack.wire.messages import parse
    from crowdtrack.wire.pipeline import Handoff

    inbox = _Inbox("s", lambda _: None)

    def file(frame):
        h = Handoff(stream="s", frame=frame, tile=1, ids=np.array([frame]),
                    modelled=np.array([False]))
        inbox._file("crowdtrack/s/checkpoint/1", (h, h.encode()), 0)

    file(20)
    file(10)  # late
    assert parse(inbox.checkpoints[1], expect=Handoff).frame == 20
    file(30)
    assert parse(inbox.checkpoints[1], expect=Handoff).frame == 30


def test_tiles_checkpoint_in_turn():
    from crowdtrack.tracker.service import checkpoint_due

    due = {f: [t for t in range(8) if checkpoint_due(t, f, 10, 8)] for f in range(1, 31)}
    assert all(len(ts) <= 1 for ts in due.values())  # one tile a frame at most
    for t in range(8):  # each tile every 10 frames
        frames = [f for f, ts in due.items() if t in ts]
        assert len(frames) == 3 and np.diff(frames).tolist() == [10, 10]
    assert [f for f in range(1, 31) if checkpoint_due(0, f, 10, 1)] == [10, 20, 30]
