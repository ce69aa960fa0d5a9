"""2D evidence as heatmaps: grids, sampling views of a set, rendering and realistic corruption."""
