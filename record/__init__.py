"""record/: runs a scene and logs every output frame to an MCAP file and live to Rerun."""
