"""The one-line progress display: text, in-place updates on a terminal, silence on a pipe."""

import io

from balancin_bringup.progress import CLEAR, ProgressLine, format_progress


def test_text_has_time_factor_eta_and_samples():
    text = format_progress(30.0, 120.0, 10.0, 3000)
    assert text == 'sim 30.0/120.0 s | 3.0x real time | ETA 30 s | 3000 samples'


def test_unbounded_run_has_no_eta():
    text = format_progress(5.0, 0.0, 5.0, 500)
    assert 'ETA' not in text and text.startswith('sim 5.0 s |')


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_terminal_status_is_redrawn_below_log_lines():
    out = _Tty()
    line = ProgressLine(out)
    assert line.enabled
    line.status('sim 1.0 s')
    line.write_line('[node] hello\n')
    line.status('sim 2.0 s')
    line.finish()
    assert out.getvalue() == (
        CLEAR + 'sim 1.0 s' + CLEAR + '[node] hello\nsim 1.0 s' + CLEAR + 'sim 2.0 s' + '\n'
    )


def test_pipe_gets_plain_lines_only():
    out = io.StringIO()
    line = ProgressLine(out)
    assert not line.enabled
    line.status('sim 1.0 s')
    line.write_line('[node] hello\n')
    line.finish()
    assert out.getvalue() == '[node] hello\n'
