"""Store-and-forward buffer: keeps until acked, evicts the oldest loudly, survives a restart."""
import logging
import time

import pytest

from edge.buffer import Buffer, BufferFull


def test_keeps_until_acked_and_reports_due(tmp_path):
    b = Buffer(tmp_path / "b.sqlite")
    for s in range(10):
        assert b.next_seq("p") == s
        b.put("p", s, 1000 + s, bytes([s]) * 100)
    assert b.frames == 10 and b.nbytes == 1000
    assert b.ack("p", [0, 1, 2, 99]) == 3
    assert b.seqs("p") == list(range(3, 10))
    due = b.due(float("inf"), limit=4)
    assert [d.seq for d in due] == [3, 4, 5, 6] and due[0].frame == bytes([3]) * 100
    now = time.time()
    assert b.due(now, limit=10) == []  # just sent, not due yet
    assert len(b.due(now + b.retry_after + 0.1, limit=10)) == 7  # due one retry_after later
    b.mark_sent(due)
    assert [d.sends for d in b.due(float("inf"), 10)][:4] == [2, 2, 2, 2]
    # back-off: re-sent twice -> due 2 x retry_after after the last send, not before
    assert [d.seq for d in b.due(time.time() + 1.5 * b.retry_after, 10)] == [7, 8, 9]
    assert [d.seq for d in b.due(time.time() + 2.5 * b.retry_after, 10)] == list(range(3, 10))


def test_full_buffer_keeps_the_newest_and_says_so(tmp_path, caplog):
    b = Buffer(tmp_path / "b.sqlite", max_bytes=10 * 100, max_frames=1000)
    with caplog.at_level(logging.WARNING, logger="polewatch.edge.buffer"):
        for s in range(15):
            b.put("p", s, s, b"x" * 100)
    assert b.seqs("p") == list(range(5, 15))
    assert b.evicted == 5
    assert [(g.first_seq, g.reason) for g in b.gaps()] == [(s, "buffer_full") for s in range(5)]
    assert sum("FULL" in r.message for r in caplog.records) == 5
    b2 = Buffer(tmp_path / "c.sqlite", max_frames=3)
    for s in range(5):
        b2.put("p", s, s, b"y")
    assert b2.seqs("p") == [2, 3, 4]
    with pytest.raises(BufferFull):
        b.put("p", 99, 99, b"z" * 2000)


def test_survives_a_restart(tmp_path):
    path = tmp_path / "b.sqlite"
    b = Buffer(path)
    for _ in range(5):
        s = b.next_seq("p")
        b.put("p", s, s, b"abc")
    b.ack("p", [0, 1])
    b.close()
    b = Buffer(path)
    assert b.seqs("p") == [2, 3, 4] and b.frames == 3 and b.nbytes == 9
    assert b.next_seq("p") == 5  # numbering continues: no collision with stored windows
    assert b.next_seq("q") == 0
