"""The suite's environment."""

import signal


def pytest_configure(config) -> None:
    # A suite started in the background by a non-interactive shell (`pytest &` in a script)
    # inherits SIGINT ignored, and so does every tsim it starts: the Ctrl-C tests (tests/
    # test_faults.py, test_record.py) would then fail, and a tsim query that Ctrl-C should stop
    # would run on. The suite is what a user at a terminal runs: Python's own handler.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
