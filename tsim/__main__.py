"""python -m tsim."""

import _signal  # the C module, already loaded with the interpreter: no import machinery runs


def _noted(_signum, _frame) -> None:
    _noted.tsim_ctrl_c["hit"] = True


# `python -m tsim` notes Ctrl-C from its first statement, before tsim.cli is found and loaded
# (that import takes milliseconds, and a KeyboardInterrupt there was a traceback of ours);
# tsim.cli's first lines find this handler's table and carry on with it.
_noted.tsim_ctrl_c = {"hit": False, "old": None}
try:
    _noted.tsim_ctrl_c["old"] = _signal.signal(_signal.SIGINT, _noted)
except ValueError:  # not the main thread (runpy from a thread)
    pass

import sys  # noqa: E402 - after the handler, on purpose

from tsim.cli import main  # noqa: E402

sys.exit(main())
