"""Honest progress: a note while the workers compile, and the elapsed time moves without results."""

from uqdrill.study import driver as P


def test_waiting_note_once_and_elapsed_moves(monkeypatch, capsys):
    clock = [100.0]
    monkeypatch.setattr(P.time, "monotonic", lambda: clock[0])
    lines = []
    pr = P.Progress("log", 8, "x", lines.append)
    clock[0] += 5
    pr.update(0, 0)
    assert not any("compiles" in m for m in lines)
    clock[0] += 6
    pr.update(0, 0)
    pr.update(0, 0)
    assert sum("compiles its numba kernel" in m for m in lines) == 1
    bar = P.Progress(True, 8, "x", lines.append)
    refreshed = []
    bar.bar.refresh = lambda *a, **k: refreshed.append(1)
    clock[0] += 2
    bar.update(0, 0)
    assert refreshed  # the bar is redrawn (elapsed time) although nothing arrived
    bar.close()
