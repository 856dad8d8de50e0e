"""analyze/: replays recordings (never the solver): surfaces, histograms, heatmaps, VTK, queries."""
