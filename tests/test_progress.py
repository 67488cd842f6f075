"""Progress in a log: timed whole lines where standard error is not a terminal."""
import io
import threading
import time

from grainpipe._progress import bar, log_interval, tick


def test_a_log_gets_timed_whole_lines_with_the_count_and_eta(monkeypatch):
    monkeypatch.setenv("GRAINPIPE_PROGRESS_INTERVAL", "0.05")
    out = io.StringIO()
    before = set(threading.enumerate())
    b = bar(total=4, desc="plane (sites)", unit="site", stream=out)
    # no thread of tqdm's own alive when the executor forks its workers
    assert not [t for t in set(threading.enumerate()) - before
                if type(t).__name__ == "TMonitor"]
    for _ in range(4):
        time.sleep(0.08)
        b.update(1)
        b.set_postfix(failed=0)  # not a line of its own
    b.close()
    text = out.getvalue()
    lines = text.splitlines()
    assert "\r" not in text and text.endswith("\n")
    assert lines and all(ln.startswith("plane (sites):") for ln in lines)
    assert len(lines) == len(set(lines)) <= 4  # one per timed refresh, none repeated
    assert "4/4" in lines[-1] and "failed=0" in lines[-1]
    assert sum("4/4" in ln for ln in lines) == 1  # the last count once, not again at close
    assert all("<" in ln for ln in lines)  # elapsed<remaining: the ETA


def test_a_log_bar_beside_another_writes_no_cursor_moves(monkeypatch):
    monkeypatch.setenv("GRAINPIPE_PROGRESS_INTERVAL", "0.05")
    other = bar(total=3, desc="points", unit="pt", stream=io.StringIO())  # still open
    out = io.StringIO()
    b = bar(total=2, desc="plane (sites)", unit="site", stream=out)
    for _ in range(2):
        time.sleep(0.08)
        b.update(1)
    b.close()
    other.close()
    lines = out.getvalue().splitlines()
    assert "\x1b" not in out.getvalue()
    assert lines and all(ln.startswith("plane (sites):") for ln in lines), lines


def test_a_short_run_writes_nothing_to_a_log(monkeypatch):
    monkeypatch.delenv("GRAINPIPE_PROGRESS_INTERVAL", raising=False)
    out = io.StringIO()
    with bar(total=100, desc="points", unit="pt", stream=out) as b:
        for _ in range(100):
            b.update(1)
    assert out.getvalue() == ""
    out = io.StringIO()
    monkeypatch.setenv("GRAINPIPE_PROGRESS_INTERVAL", "0.01")
    with bar(total=3, desc="points", unit="pt", stream=out, progress=False) as b:
        for _ in range(3):
            time.sleep(0.02)
            b.update(1)
    assert out.getvalue() == ""  # --quiet: nothing at all


def test_a_terminal_gets_tqdm_bar():
    class Tty(io.StringIO):
        def isatty(self):
            return True
    out = Tty()
    with bar(total=2, desc="points", unit="pt", stream=out) as b:
        b.update(2)
    assert "\r" in out.getvalue() and "2/2" in out.getvalue()


def test_the_interval_falls_back_to_a_minute(monkeypatch):
    for bad in ("soon", "0", "-5", "nan"):
        monkeypatch.setenv("GRAINPIPE_PROGRESS_INTERVAL", bad)
        assert log_interval() == 60.0, bad
    monkeypatch.setenv("GRAINPIPE_PROGRESS_INTERVAL", "2.5")
    assert log_interval() == 2.5


def test_a_tick_between_updates_writes_a_timed_line(monkeypatch):
    monkeypatch.setenv("GRAINPIPE_PROGRESS_INTERVAL", "0.05")
    out = io.StringIO()
    b = bar(total=3, desc="plane", unit="pt", stream=out)
    calls = []
    refresh = b.refresh
    b.refresh = lambda **kw: calls.append(kw) or refresh(**kw)
    tick(b)
    assert out.getvalue() == "" and not calls  # not before the first interval
    time.sleep(0.08)
    tick(b)
    assert out.getvalue().startswith("plane:") and "0/3" in out.getvalue()
    tick(b)
    assert len(calls) == 1  # not again within the interval
    time.sleep(0.08)
    tick(b)
    assert len(calls) == 2
    b.close()
    written = out.getvalue()
    quiet = bar(total=3, desc="plane", unit="pt", stream=out, progress=False)
    time.sleep(0.08)
    tick(quiet)
    assert out.getvalue() == written  # --quiet: still nothing


def test_a_long_point_shows_in_the_log_before_it_ends(monkeypatch, tmp_path, capsys):
    from grainpipe.executor import run_points
    from grainpipe.store import Claims

    monkeypatch.setenv("GRAINPIPE_PROGRESS_INTERVAL", "0.1")
    monkeypatch.setattr(Claims, "HEARTBEAT", 0.05)
    seen = []

    def slow(x):
        time.sleep(0.4)
        seen.append(capsys.readouterr().err)  # what the log held while it ran
        return {"y": x}

    out = run_points(slow, [{"x": 1.0}], tmp_path / "store", workers=1, desc="slow")
    assert out[0]["ok"]
    assert "slow:" in seen[0] and "0/1" in seen[0]


def _slow_ladder(site, store, ladder, offers=None):
    time.sleep(0.4)
    return {"site": {"mu": site[0]}, "tally": {}}


def test_ladders_by_site_show_in_the_log_while_they_run(monkeypatch, tmp_path, capsys):
    from grainpipe.atlas import ladder
    from grainpipe.store import Claims

    monkeypatch.setenv("GRAINPIPE_PROGRESS_INTERVAL", "0.1")
    monkeypatch.setattr(Claims, "HEARTBEAT", 0.05)
    monkeypatch.setattr(ladder, "_one_ladder", _slow_ladder)  # (the forked worker's too)
    monkeypatch.setattr(ladder, "_ladder_costs", lambda sites, store, ladder: {
        s: 1.0 for s in sites})
    out = ladder._by_site([(0.3, 0.5)], tmp_path, 1, True, None, {"desc": "plane"})
    assert out == {(0.3, 0.5): {"mu": 0.3}}
    err = capsys.readouterr().err
    assert "plane (sites):" in err and "0/1" in err  # a line before the ladder ended
