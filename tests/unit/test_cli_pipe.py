"""A reader that closes the pipe early (`repro check | head -1`) gets no traceback on stderr."""

import subprocess
import sys


def test_closed_stdout_pipe_ends_quietly():
    proc = subprocess.Popen([sys.executable, "-m", "repro.cli", "check"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the first line is written
    err = proc.stderr.read().decode()
    code = proc.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert code == 141
