"""tsim: tsunami impact on an urban coastline, simulated and recorded.

One installed package with three layers, each in its own folder of the source tree:
tsim.sim (sim/: the physics), tsim.record (record/: runs a scene into an MCAP recording and
Rerun), tsim.analyze (analyze/: replays recordings); the command line is tsim.cli. Each layer
imports only those before it; `tsim.__version__` is here, for all of them, without the CLI.
"""


def __getattr__(name: str):
    """`tsim.__version__`, read from the installed package's metadata when first asked for (the
    package root imports nothing: `tsim`'s start-up notes Ctrl-C from tsim.cli's first line)."""
    if name != "__version__":
        raise AttributeError(f"module 'tsim' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("tsim")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "0.0.0"
