"""Face-specific analysis: symmetry plane, central profile, nose landmarks, canonical frame, raw-scan
segmentation, elliptical crop, and the procedural faces (product code: Add > Mesh and the photo prior).

May import ``core.geometry`` and ``core.registration``.
"""
