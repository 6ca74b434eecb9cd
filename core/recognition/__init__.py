"""Recognition: gallery, matching and pruning, the PCA baseline, and CMC / ROC / VR / EER measures.

May import ``core.geometry``, ``core.registration`` and ``core.face`` (preparing a scan aligns and crops it).
"""
