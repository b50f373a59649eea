"""Timing helpers shared by the benchmark scripts."""
import subprocess
import tempfile
import time


def best(fn, repeat=5):
    """Shortest of ``repeat`` timed calls of ``fn`` (s), and the output of the last call."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def command_seconds(cmd, plot_name):
    """Wall time (s) of a ``vdyn`` command in a new process, without and with ``--plot TMP/plot_name``.

    ``cmd`` may contain ``{tmp}``, replaced by a temporary folder for the outputs.
    """
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [c.format(tmp=tmp) for c in cmd]
        times = []
        for extra in ([], ["--plot", f"{tmp}/{plot_name}"]):
            t = time.perf_counter()
            subprocess.run(cmd + extra, check=True, capture_output=True)
            times.append(time.perf_counter() - t)
    return tuple(times)
