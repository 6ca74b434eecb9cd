"""Photo to point cloud: image loading and colour, face detection, depth modes, the fitted face prior,
Linear Pixel Shuffling.

May import ``core.geometry`` and ``core.face`` (the prior is built from the procedural face).
"""
