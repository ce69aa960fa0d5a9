"""The values of the 2D stage's choice parameters, apart from the stages themselves.

The parameter tables (``ros.graph_params``) need only these names; the stages that implement them import
torch and OpenCV, which every node would otherwise load at start.
"""

from __future__ import annotations

__all__ = ["HEATMAP_SOURCES", "NETWORK_FUSIONS", "EPIPOLAR_REDUCTIONS", "NETWORK_CROPS"]

#: Values of fusion_node's ``source`` parameter.
HEATMAP_SOURCES = ("ground_truth", "network", "blazepose")
#: How the network source fuses views: its checkpoint's layer, none, or the training-free epipolar Sum / Max.
NETWORK_FUSIONS = ("learned", "none", "sum", "max")
#: Values of fusion_node's ``epipolar`` parameter ('none' = no fusion).
EPIPOLAR_REDUCTIONS = ("none", "sum", "max", "mean")
#: Crops of fusion_node's network source ('whole': no crop, the image resized) and of ``mvpose eval``
#: (which adds 'ground_truth', the paper's protocol).
NETWORK_CROPS = ("whole", "detector", "tracked")
