"""tsim.analyze: replays recordings through tsim.record.reader, never the solver (it imports
neither numba nor pybullet): surfaces, histograms, heatmaps, VTK for ParaView, the DuckDB
forensic queries and the comparison of runs."""
