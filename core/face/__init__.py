"""Face-specific analysis: symmetry plane, central profile, nose landmarks, canonical frame, raw-scan
segmentation, elliptical crop, and the procedural faces (product code: Add > Mesh and the photo prior).

May import ``core.geometry`` and ``core.registration``. "Wang et al. 2006" in the docstrings: Wang, Pan,
Wu and Wang, "Exploring Facial Expression Effects in 3D Face Recognition Using Partial ICP", ACCV 2006.
"""
