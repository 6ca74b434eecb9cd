"""Test data and experiment drivers (not shipped: the manifest excludes this folder from the extension zip).

The virtual range scanner, probe generators, face-model loaders, expression sets and the alignment and
expression experiments (the protocol of Wang, Pan, Wu and Wang, "Exploring Facial Expression Effects in 3D
Face Recognition Using Partial ICP", ACCV 2006) that scripts, benchmarks and tests use.
May import ``core``; ``core`` never imports this.
"""
