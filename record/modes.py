"""Where a recording's frames go besides the MCAP file: `tsim record --rerun MODE`.

One enumeration for the command line's choices, the recorder and the Rerun sink; a str enum, so
that a mode compares equal to its name ("save" == RerunMode.SAVE) and prints as it.
"""

import enum


class RerunMode(enum.StrEnum):
    """tsim record's --rerun modes."""

    OFF = "off"  # the MCAP file only (record.rerun_log and rerun are not imported)
    SAVE = "save"  # an .rrd file beside the MCAP file (the default)
    SPAWN = "spawn"  # a native viewer, started (or the one already on the gRPC port)
    SERVE = "serve"  # a gRPC stream and a web viewer on 127.0.0.1, their URL printed

    @property
    def streams(self) -> bool:
        """Whether frames go to a live viewer (spawn, serve) rather than a file or nowhere."""
        return self in (RerunMode.SPAWN, RerunMode.SERVE)


RERUN_MODES = tuple(m.value for m in RerunMode)
