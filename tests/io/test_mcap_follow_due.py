"""McapFollower.updates(due=...): a consumer that put records off gets an Update of no new records when it asks,
so records that came before a stall are not left unread until the log ends."""

from __future__ import annotations

from pathlib import Path

from ripcli.io.mcap.follow import McapFollower

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "fixtures" / "line-drawing" / "demo-001.mcap"


def test_due_gives_an_update_without_records_and_idle_still_ends(tmp_path: Path) -> None:
    target = tmp_path / "growing.mcap"
    data = DEMO.read_bytes()
    target.write_bytes(data[:len(data) // 2])  # a log cut mid-way: no footer, the writer stalled
    asks = iter([False, True, False])
    with McapFollower(target, idle=0.3, poll=0.01) as follower:
        updates = list(follower.updates(due=lambda: next(asks, False)))
    assert updates[0].records > 0 and updates[0].ended is None
    assert [(u.records, u.ended) for u in updates[1:]] == [(0, None), (0, "idle")]
    assert updates[1].bytes_complete == updates[0].bytes_complete
    assert target.read_bytes() == data[:len(data) // 2]  # only ever read
