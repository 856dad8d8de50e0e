"""tsim.record: runs a scene (`recorder.record`) and logs every output frame to an MCAP file
(`mcap_writer`, the names in `topics`) and live to Rerun (`rerun_log`, imported only when asked
for); `reader.RunReader` reads a recording back, as untrusted input, without numba or pybullet."""
