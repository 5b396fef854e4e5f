"""ros/process.py's node registry (recording_nodes, Registered), without rclpy: any class can take the mixin."""

from eqtrack_ros.ros import process


class _Made(process.Registered):
    pass


def test_nested_recordings_each_get_their_own_nodes():
    with process.recording_nodes() as outer:
        with process.recording_nodes() as inner:  # empty, so equal to `outer` while both are
            pass
        made = _Made()
        with process.recording_nodes() as third:
            other = _Made()
    assert outer == [made] and inner == [] and third == [other]
    assert process._BUILDS == []
    _Made()  # outside any recording: recorded nowhere
    assert outer == [made] and process._BUILDS == []


def test_stop_process_prints_a_hung_processs_stacks_before_killing_it(tmp_path):
    """closed_loop.stop_process: a child that ignores SIGINT gets SIGUSR1 (every node executable dumps its threads'
    stacks on it, as this child does with faulthandler) and then SIGKILL; the stacks are in its log."""
    import signal
    import subprocess
    import sys
    import time

    from eqtrack_ros.ros.closed_loop import stop_process

    code = ("import faulthandler, signal, sys, time\n"
            "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "def stuck_in_shutdown():\n"
            "    while True: time.sleep(0.01)\n"
            "print('ready', flush=True)\n"
            "stuck_in_shutdown()\n")
    log = tmp_path / "child.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=fh, stderr=subprocess.STDOUT)
        while "ready" not in log.read_text():  # handlers installed (counted by the child's own output, no clock)
            assert proc.poll() is None
            time.sleep(0.01)
        assert stop_process(proc, timeout=0.5) == -signal.SIGKILL
    text = log.read_text()
    assert "stuck_in_shutdown" in text and ("Current thread" in text or "Thread 0x" in text), text


def test_an_interrupt_that_escapes_main_exits_0_after_its_cleanup():
    """The race of CI's flaky `replay --loop` SIGINT: rclpy's C handler invalidates the context, so a publish raises,
    and Python's SIGINT handler raises KeyboardInterrupt at the first bytecode of the `with` block's __exit__ (here
    an __exit__ that raises it, as the signal did), outside what interrupted_by_signal_is_done can catch."""
    import pytest

    class _SignalArrivesInExit:
        def __enter__(self):
            return self

        def __exit__(self, *exc):
            raise KeyboardInterrupt

    cleaned = []

    @process.interrupt_exits_0
    def main():
        try:
            with _SignalArrivesInExit():
                raise RuntimeError("Failed to publish: publisher's context is invalid")
        finally:
            cleaned.append(True)
        return 1  # not reached

    assert main() == 0 and cleaned == [True]

    @process.interrupt_exits_0
    def fails():
        raise RuntimeError("a real error")

    with pytest.raises(RuntimeError, match="a real error"):  # everything else still propagates
        fails()
    assert process.interrupt_exits_0(lambda: 3)() == 3
