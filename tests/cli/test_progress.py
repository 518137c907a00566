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
