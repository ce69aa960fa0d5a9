"""3D skeletons from multi-view evidence: the pictorial structure model (PSM/RPSM), its max-product solver,
limb priors, and lifting of any 2D input.
"""
