"""tsim: tsunami impact on an urban coastline, simulated and recorded.

One installed package with three layers, each in its own folder of the source tree:
tsim.sim (sim/: the physics), tsim.record (record/: runs a scene into an MCAP recording and
Rerun), tsim.analyze (analyze/: replays recordings); the command line is tsim.cli. Each layer
imports only those before it; `tsim.__version__` is here, for all of them, without the CLI.
"""

import _signal  # the C module, loaded with the interpreter: signal.py's enums take ms to build
import sys as _sys

# The `tsim` command notes a Ctrl-C from its first line on, before any import (see
# tsim.cli._StartupSigint, which takes the flag over); a library import of tsim changes nothing.
STARTUP_SIGINT = {"hit": False, "old": None}
# argv[0]: the console script, or "-m" while `python -m tsim` imports this package
if _sys.argv and (_sys.argv[0].rsplit("/", 1)[-1] == "tsim" or _sys.argv[0] == "-m"):

    def _noted(_signum, _frame) -> None:
        STARTUP_SIGINT["hit"] = True

    try:
        STARTUP_SIGINT["old"] = _signal.signal(_signal.SIGINT, _noted)
    except ValueError:  # not the main thread
        pass
from importlib.metadata import PackageNotFoundError, version  # noqa: E402 - after the handler

try:
    __version__ = version("tsim")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"
