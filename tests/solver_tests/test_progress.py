"""Progress readable in logs (solver.core.progress): plain lines every 10% or 30 s when
the stream is not a terminal, tqdm on a terminal, nothing when disabled."""

import io

from solver.core.progress import LOG_SECONDS, LogProgress, progress_bar


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_a_log_gets_a_line_every_tenth_and_one_at_the_end():
    stream, clock = io.StringIO(), _Clock()
    bar = LogProgress(200, "export-vtk", "frame", stream=stream, clock=clock)
    for _ in range(200):
        clock.now += 0.01
        bar.update(1)
    bar.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10  # 10%, 20%, ... 100%; close adds nothing new
    assert "\r" not in stream.getvalue()
    assert lines[0].startswith("export-vtk:  10% (20/200 frame)")
    assert lines[-1].startswith("export-vtk: 100% (200/200 frame)")


def test_a_slow_run_gets_a_line_every_30_seconds():
    stream, clock = io.StringIO(), _Clock()
    bar = LogProgress(1000, "run", "step", stream=stream, clock=clock)
    for _ in range(50):  # 5% of the work over 50 x 10 s
        clock.now += 10.0
        bar.update(1)
    lines = stream.getvalue().splitlines()
    assert len(lines) == int(500 / LOG_SECONDS)
    bar.set_postfix_str("dt 1e-4 s")
    bar.close()  # the state at the close, with its postfix
    assert stream.getvalue().splitlines()[-1].endswith("[dt 1e-4 s]")


def test_progress_bar_chooses_by_the_stream():
    piped = progress_bar(10, "pdf", "frame", stream=io.StringIO())
    assert isinstance(piped, LogProgress)
    silent = progress_bar(10, "pdf", "frame", enabled=False, stream=io.StringIO())
    with silent:
        silent.update(10)
    assert silent.stream is None

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    bar = progress_bar(10, "pdf", "frame", stream=Terminal())
    assert type(bar).__name__ == "tqdm" or hasattr(bar, "format_meter")
    bar.close()
