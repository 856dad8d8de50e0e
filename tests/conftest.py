"""The suite's environment."""

import os
import signal

# The suite runs on two pytest-xdist workers (pyproject's addopts), each a numba process with two
# OpenMP threads on this machine's two cores: OpenMP's threads spin while they wait, and two
# spinning processes slow each other far more than twice (docs/speed.md). Passive waiting, set
# here before any worker loads numba, gives each its share; the tsim processes the tests start
# inherit it. A lone run (-n 0) keeps OpenMP's default.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def pytest_configure(config) -> None:
    # A suite started in the background by a non-interactive shell (`pytest &` in a script)
    # inherits SIGINT ignored, and so does every tsim it starts: the Ctrl-C tests (tests/
    # test_faults.py, test_record.py) would then fail, and a tsim query that Ctrl-C should stop
    # would run on. The suite is what a user at a terminal runs: Python's own handler.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
