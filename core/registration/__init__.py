"""Registration of one shape onto another: partial ICP (p-rate, automatic overlap), CPD (rigid + scale,
nonrigid) and depth-image registration.

May import ``core.geometry``; nothing face-specific. Partial ICP and its p-rate: Wang, Pan, Wu and Wang,
"Exploring Facial Expression Effects in 3D Face Recognition Using Partial ICP", ACCV 2006.
"""
