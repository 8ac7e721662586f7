"""The progress display: plain lines off a terminal, throttled, with the whole's ETA."""

import io

from mjvault.viz.progress import Progress


def test_plain_lines_are_throttled_but_every_new_phase_shows():
    out = io.StringIO()
    p = Progress(100, label="optimize", stream=out, interval_s=3600.0)
    p.update(10, "screen gen 1", kind="screen")
    p.update(20, "screen gen 2", kind="screen")  # within the interval: not printed
    p.update(30, "polish start 1", kind="polish")  # a new phase: printed
    p.close("best 7.38 m")
    lines = out.getvalue().splitlines()
    assert len(lines) == 3, lines
    assert lines[0].startswith("optimize  10% | screen gen 1 | elapsed ")
    assert "ETA" in lines[0] and lines[1].startswith("optimize  30% | polish start 1")
    assert lines[2].startswith("optimize done | best 7.38 m")


def test_eta_is_of_the_whole_work():
    p = Progress(100, stream=io.StringIO(), terminal=False)
    p.start -= 10.0  # ten seconds in
    assert abs(p.eta_s(25) - 30.0) < 0.5  # a quarter done in 10 s: 30 s to go
    assert p.eta_s(0) == float("inf")


def test_on_a_terminal_one_line_is_updated_in_place():
    out = io.StringIO()
    p = Progress(10, label="validate", stream=out, terminal=True)
    for k in range(10):
        p.update(k, f"step {k}")
    p.close("done")
    text = out.getvalue()
    assert "\r" in text and text.count("\n") <= 1 and "step 9" in text


def test_work_past_its_plan_shows_no_time_left_as_unknown():
    """An optimiser whose solver runs past its planned iterations raises the plan to the
    work done: the display then says the time left is unknown, not zero."""
    out = io.StringIO()
    p = Progress(100, label="optimize", stream=out, terminal=False)
    p.start -= 10.0
    p.update(100, "free solve", kind="free")
    assert p.eta_s(100) == float("inf") and p.eta_s(50) > 0.0
    assert out.getvalue().rstrip().endswith("ETA ?"), out.getvalue()
    bar = io.StringIO()
    p = Progress(10, label="optimize", stream=bar, terminal=True)
    p.update(10, "free solve")
    assert "time left unknown" in bar.getvalue()
    p.close()  # the line left on the terminal: the status, not a claim of overrun
    assert "time left unknown" not in bar.getvalue().replace("\r", "\n").splitlines()[-1]
