"""Registration of one shape onto another: partial ICP (p-rate, automatic overlap), CPD (rigid + scale,
nonrigid) and depth-image registration.

May import ``core.geometry``; nothing face-specific.
"""
