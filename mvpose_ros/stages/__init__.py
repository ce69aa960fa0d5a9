"""Choices of the graph's stages from node parameters (the 2D heatmap source), above heatmaps and detectors."""
