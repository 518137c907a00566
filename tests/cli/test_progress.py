import io

from mvpose_cli.progress import StepProgress


def test_plain_lines_without_a_terminal(monkeypatch):
    clock = iter([0.0, 10.0, 40.0, 41.0, 100.0, 100.0])
    monkeypatch.setattr("mvpose_cli.progress.time.monotonic", lambda: next(clock))
    out = io.StringIO()
    p = StepProgress(out, interval_s=30.0)
    p("assignment", 0, 4)  # starts the step (t = 0)
    p("assignment", 1, 4)  # t = 10: within the interval, no line
    p("assignment", 2, 4)  # t = 40: a line, ETA from the rate so far
    p("assignment", 3, 4)  # t = 41: no line
    p("assignment", 4, 4)  # t = 100: the end always gets a line
    p("sub-trees", 0, 2)  # a new step
    p.close()
    lines = out.getvalue().splitlines()
    assert lines == [
        "assignment: 0/4",
        "assignment: 2/4 (50 %), 0:00:40 elapsed, ETA 0:00:40",
        "assignment: 4/4 (100 %), 0:01:40 elapsed, ETA 0:00:00",
        "sub-trees: 0/2",
    ]


def test_a_unit_adds_the_rate_so_far(monkeypatch):
    clock = iter([0.0, 4.0, 8.0])
    monkeypatch.setattr("mvpose_cli.progress.time.monotonic", lambda: next(clock))
    out = io.StringIO()
    p = StepProgress(out, interval_s=30.0, unit="frames")
    p("estimating", 0, 20)
    p("estimating", 10, 20)  # t = 4: within the interval, no line
    p("estimating", 20, 20)  # t = 8: 20 frames in 8 s
    p.close()
    assert out.getvalue().splitlines() == [
        "estimating: 0/20",
        "estimating: 20/20 (100 %), 0:00:08 elapsed, ETA 0:00:00, 2.5 frames/s",
    ]


def test_the_terminal_bar_shows_the_rate(monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    clock = iter([0.0, 0.0, 2.0, 4.0])  # the step's start, then one reading per update
    monkeypatch.setattr("mvpose_cli.progress.time.monotonic", lambda: next(clock))
    out = Terminal()
    p = StepProgress(out, unit="frames")
    p("estimating", 0, 8)
    p("estimating", 4, 8)
    p("estimating", 8, 8)
    p.close()
    assert "2 frames/s" in out.getvalue()
